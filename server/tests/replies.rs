//! The parts of a reply a request chooses (`reply`: `least`, `barriers`): a lean reply
//! carries the same control as the full one, and a malformed selection is refused.

use std::time::Instant;

use polycbf_proto::{
    BatchItem, BatchReply, BatchRequest, ErrorCode, FilterReply, FilterRequest, Format, MapUpdate,
    ObstacleSpec, ParamsPatch, ReplyParts, ShapeRef,
};
use polycbf_server::fleet::Fleet;
use polycbf_server::service::{handle_batch, handle_filter};
use polycbf_server::store::MapStore;

const FORMATS: [Format; 2] = [Format::Json, Format::Postcard];

/// A hall of boxes in a row, the robots' paths running past and into them.
fn hall() -> (tempfile::TempDir, MapStore) {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    let obstacles = (0..6)
        .map(|k| {
            let x = 1.5 * k as f64;
            ObstacleSpec {
                id: format!("box-{k}"),
                vertices: vec![[x, 1.0], [x + 1.0, 1.0], [x + 1.0, 2.0], [x, 2.0]].into(),
            }
        })
        .collect();
    let update = MapUpdate {
        obstacles: Some(obstacles),
        ..MapUpdate::default()
    };
    store.apply("hall", update).unwrap();
    (dir, store)
}

/// Robot `k` below the boxes, driving up into them: single integrators and unicycles,
/// near enough to each other to be peers.
fn request(k: usize) -> FilterRequest {
    let x = 0.4 * k as f64;
    let (model, state, u_nom) = if k % 2 == 0 {
        ("single_integrator", vec![x, 0.2], vec![0.3, 1.0])
    } else {
        ("unicycle", vec![x, 0.3, 1.2, 0.5], vec![0.1, 0.5])
    };
    FilterRequest {
        shape: ShapeRef::Vertices(vec![[0.15, 0.0], [-0.1, 0.1], [-0.1, -0.1]].into()),
        model: model.into(),
        state,
        u_nom,
        params: Some(ParamsPatch {
            gamma: Some(2.0),
            ..ParamsPatch::default()
        }),
        reply: None,
    }
}

/// `full` and `lean` replies to one request: the same input and status, the least
/// barrier the first of least `h` in the full list, and no list in the lean one. The
/// requests are the same and are filtered alike, so their numbers are equal exactly.
fn same_control(full: &FilterReply, lean: &FilterReply, what: &str) {
    assert_eq!(full.u, lean.u, "{what}");
    assert_eq!(full.status, lean.status, "{what}");
    assert_eq!(full.violation, lean.violation, "{what}");
    assert!(
        !full.barriers.is_empty(),
        "{what}: the robot meets no barrier"
    );
    assert!(lean.barriers.is_empty(), "{what}");
    let min = full
        .barriers
        .iter()
        .map(|b| b.h)
        .fold(f64::INFINITY, f64::min);
    let first = full.barriers.iter().find(|b| b.h == min).unwrap();
    let least = lean
        .least
        .as_ref()
        .expect("a lean reply names its least barrier");
    assert_eq!(
        (least.kind, &least.id, least.h),
        (first.kind, &first.id, min),
        "{what}"
    );
    assert_eq!(full.least, lean.least, "{what}");
}

#[test]
fn a_lean_reply_carries_the_full_replys_control() {
    let (_dir, store) = hall();
    for format in FORMATS {
        for k in 0..4 {
            let ask = |request: &FilterRequest| {
                // A fresh fleet each time: the robot meets the same (empty) table.
                let bytes = handle_filter(
                    &store,
                    &Fleet::default(),
                    "hall",
                    "r",
                    format,
                    &format.encode(request),
                )
                .unwrap();
                let reply: FilterReply = format.decode_reply(&bytes).unwrap();
                (reply, bytes.len())
            };
            let (full, full_len) = ask(&request(k));
            let (lean, lean_len) = ask(&request(k).with_reply(ReplyParts::LEAST));
            same_control(&full, &lean, &format!("{format:?}, robot {k}"));
            assert!(lean_len < full_len, "{format:?}: {lean_len} >= {full_len}");
            let (bare, _) = ask(&request(k).with_reply(ReplyParts::NONE));
            assert_eq!((bare.u, bare.least, bare.barriers), (lean.u, None, vec![]));
        }
    }
}

#[test]
fn a_lean_batch_carries_the_full_batchs_control() {
    let (_dir, store) = hall();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let batch = |parts: Option<ReplyParts>| BatchRequest {
        robots: (0..12)
            .map(|k| BatchItem {
                robot: format!("r{k}"),
                request: match parts {
                    Some(p) => request(k).with_reply(p),
                    None => request(k),
                },
            })
            .collect(),
        deadline_ms: None,
    };
    for format in FORMATS {
        let ask = |request: &BatchRequest| {
            let payload = format.encode(request);
            let fleet = Fleet::default();
            let bytes = handle_batch(
                &store,
                &fleet,
                &pool,
                "hall",
                format,
                &payload,
                Instant::now(),
            )
            .unwrap();
            let reply: BatchReply = format.decode_reply(&bytes).unwrap();
            (reply, bytes.len())
        };
        let (full, full_len) = ask(&batch(Some(ReplyParts::FULL)));
        let (lean, lean_len) = ask(&batch(None));
        assert!(lean_len < full_len, "{format:?}: {lean_len} >= {full_len}");
        assert_eq!(full.results.len(), lean.results.len());
        let peers = (full.results.iter())
            .filter_map(|r| r.ok())
            .flat_map(|r| &r.barriers)
            .filter(|b| b.kind == polycbf_proto::BarrierKind::Peer)
            .count();
        assert!(peers > 0, "{format:?}: the robots never meet as peers");
        for (f, l) in full.results.iter().zip(&lean.results) {
            let what = format!("{format:?}, {}", f.robot);
            same_control(f.ok().expect(&what), l.ok().expect(&what), &what);
        }
    }
}

/// An unknown or repeated part is refused `bad_request` naming `reply[k]`: a robot's
/// request whole, in a batch that item alone (as its other limits are), in either
/// encoding. A `reply` that is not a list of names does not decode: the request, or the
/// whole batch, is refused `bad_request`.
#[test]
fn a_malformed_selection_is_refused() {
    let (_dir, store) = hall();
    let fleet = Fleet::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let names = |n: &[&str]| Some(n.iter().map(|s| s.to_string()).collect());
    for (reply, field) in [
        (names(&["least", "colour"]), "reply[1]"),
        (names(&["barriers", "barriers"]), "reply[1]"),
        (names(&["all"]), "reply[0]"),
    ] {
        let bad = FilterRequest {
            reply,
            ..request(0)
        };
        for format in FORMATS {
            let e = handle_filter(&store, &fleet, "hall", "r", format, &format.encode(&bad))
                .unwrap_err();
            assert_eq!(e.code, ErrorCode::BadRequest, "{format:?}: {e}");
            assert!(e.message.starts_with(field), "{format:?}: {e}");
            let batch = BatchRequest {
                robots: vec![
                    BatchItem {
                        robot: "bad".into(),
                        request: bad.clone(),
                    },
                    BatchItem {
                        robot: "good".into(),
                        request: request(2),
                    },
                ],
                deadline_ms: None,
            };
            let payload = format.encode(&batch);
            let bytes = handle_batch(
                &store,
                &fleet,
                &pool,
                "hall",
                format,
                &payload,
                Instant::now(),
            )
            .unwrap();
            let reply: BatchReply = format.decode_reply(&bytes).unwrap();
            let e = reply.results[0].error().expect("the bad item is refused");
            assert_eq!(e.code, ErrorCode::BadRequest, "{format:?}: {e}");
            assert!(e.message.starts_with(field), "{format:?}: {e}");
            assert!(reply.results[1].ok().is_some(), "{format:?}");
        }
    }
    let json = String::from_utf8(Format::Json.encode(&request(0))).unwrap();
    let wrong = json.replace(r#""reply":null"#, r#""reply":"least""#);
    assert_ne!(wrong, json);
    let e = handle_filter(&store, &fleet, "hall", "r", Format::Json, wrong.as_bytes()).unwrap_err();
    assert_eq!(e.code, ErrorCode::BadRequest, "{e}");
    assert!(e.message.contains("invalid type"), "{e}");
    let batch = format!(r#"{{"robots": [{{"robot": "r", "request": {wrong}}}]}}"#);
    let e = handle_batch(
        &store,
        &fleet,
        &pool,
        "hall",
        Format::Json,
        batch.as_bytes(),
        Instant::now(),
    )
    .unwrap_err();
    assert_eq!(e.code, ErrorCode::BadRequest, "{e}");
}
