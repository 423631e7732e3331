//! Maps in 3D (protocol version 9): written, read back, kept across a restart and edited
//! as 2D maps are; every bad 3D input refused with its code and a message naming the
//! field; and the requests a 3D map does not serve yet refused clearly.

use std::time::Instant;

use polycbf_proto::{
    AgentSample, BatchItem, BatchRequest, ErrorBody, ErrorCode, FilterRequest, Format, Keys,
    MapRecord, MapState, MapUpdate, ObstacleSpec, ShapeRef, Vertices,
};
use polycbf_server::fleet::Fleet;
use polycbf_server::service::{handle_batch, handle_filter, handle_map_read, handle_map_write};
use polycbf_server::store::MapStore;

/// The box `[x0, x1] × [y0, y1] × [z0, z1]`, its eight corners.
fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> Vertices {
    let mut corners = Vec::new();
    for x in [lo[0], hi[0]] {
        for y in [lo[1], hi[1]] {
            for z in [lo[2], hi[2]] {
                corners.push([x, y, z]);
            }
        }
    }
    corners.into()
}

fn part(id: &str, vertices: Vertices) -> ObstacleSpec {
    ObstacleSpec {
        id: id.into(),
        vertices,
    }
}

/// A hangar: a pillar, a shelf in the air, and a drone's shape.
fn hangar() -> MapUpdate {
    MapUpdate {
        obstacles: Some(vec![
            part("pillar", cuboid([1.0, 1.0, 0.0], [1.5, 1.5, 4.0])),
            part("shelf", cuboid([3.0, 0.0, 2.0], [5.0, 1.0, 2.2])),
        ]),
        shapes: Some(
            [(
                "drone".to_string(),
                cuboid([-0.3, -0.3, -0.1], [0.3, 0.3, 0.1]),
            )]
            .into(),
        ),
        dimension: Some(3),
        ..MapUpdate::default()
    }
}

/// A 2D map's obstacle.
fn square(id: &str) -> ObstacleSpec {
    part(
        id,
        vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]].into(),
    )
}

fn read(store: &MapStore, map: &str, format: Format) -> MapState {
    let bytes = handle_map_read(store, &Keys::default(), map, format, None).unwrap();
    format.decode_reply(&bytes).unwrap()
}

fn write(
    store: &MapStore,
    map: &str,
    format: Format,
    update: &MapUpdate,
) -> Result<u64, ErrorBody> {
    let reply = handle_map_write(store, map, format, Some(&format.encode(update)))?;
    let ack: polycbf_proto::MapAck = format.decode_reply(&reply).unwrap();
    Ok(ack.version)
}

/// A 3D map written in either encoding reads back as written in both, its polyhedra
/// built in `state.obstacles` order with their boxes (the 2D fields empty), and comes
/// back the same from disk after a restart.
#[test]
fn a_3d_map_is_read_back_as_written_and_survives_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    let update = hangar();
    for (format, map) in [(Format::Json, "hangar"), (Format::Postcard, "loft")] {
        assert_eq!(write(&store, map, format, &update), Ok(1));
    }
    let want = MapState {
        map: "hangar".into(),
        version: 1,
        obstacles: update.obstacles.clone().unwrap(),
        shapes: update.shapes.clone().unwrap(),
        dimension: 3,
        ..MapState::default()
    };
    for format in [Format::Json, Format::Postcard] {
        assert_eq!(read(&store, "hangar", format), want, "{format:?}");
        let loft = read(&store, "loft", format);
        assert_eq!(
            loft,
            MapState {
                map: "loft".into(),
                ..want.clone()
            },
            "{format:?}"
        );
    }
    let held = store.get("hangar").unwrap();
    assert!(held.is_3d());
    assert_eq!((held.solids.len(), held.solid_boxes.len()), (2, 2));
    assert_eq!(held.solid_boxes[1].min, [3.0, 0.0, 2.0]);
    assert_eq!(held.solid_boxes[1].max, [5.0, 1.0, 2.2]);
    assert_eq!(held.solids[0].faces().len(), 6);
    assert!(held.solid_shapes.contains_key("drone"));
    assert!(held.obstacles.is_empty() && held.shapes.is_empty() && held.grid.is_empty());
    // The broad phase: the shelf is 1 m above a point under it, the pillar 2.5 m away.
    let mut near = Vec::new();
    held.solids_within(&[4.0, 0.5, 1.0], 1.0, &mut near);
    assert_eq!(near, [1]);
    near.clear();
    held.solids_within(&[4.0, 0.5, 1.0], 2.6, &mut near);
    assert_eq!(near, [0, 1]);
    drop(held);
    drop(store);

    let store = MapStore::open(dir.path()).unwrap();
    assert!(store.quarantined().is_empty(), "{:?}", store.quarantined());
    assert_eq!(read(&store, "hangar", Format::Json), want);
    assert_eq!(store.get("hangar").unwrap().solids.len(), 2);
    // Versions go on, and the dimension stays without being repeated.
    let again = MapUpdate {
        obstacles: Some(vec![part("pillar", cuboid([0.0; 3], [1.0; 3]))]),
        ..MapUpdate::default()
    };
    assert_eq!(write(&store, "hangar", Format::Json, &again), Ok(2));
    let state = read(&store, "hangar", Format::Json);
    assert_eq!((state.dimension, state.shapes.len()), (3, 1));
}

/// A map file written before version 9, without `dimension`, loads as a 2D map.
#[test]
fn a_map_file_without_a_dimension_loads_as_2d() {
    let dir = tempfile::tempdir().unwrap();
    let body = r#"{"map": "old", "version": 4, "obstacles": [{"id": "a", "vertices": [[0, 0], [1, 0], [0, 1]]}], "defaults": {}, "shapes": {}}"#;
    std::fs::write(dir.path().join("old.json"), body).unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    assert!(store.quarantined().is_empty(), "{:?}", store.quarantined());
    let held = store.get("old").unwrap();
    assert_eq!((held.state.dimension, held.obstacles.len()), (2, 1));
    assert!(held.solids.is_empty() && held.solid_shapes.is_empty());
}

/// Upserts and removals on a 3D map work by id as on a 2D map; an upsert of the other
/// dimension is refused, naming it, and changes nothing.
#[test]
fn a_3d_map_takes_upserts_and_removals() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    store.apply("hangar", hangar()).unwrap();
    let edit = MapUpdate {
        upsert: Some(vec![
            part("shelf", cuboid([3.0, 0.0, 3.0], [5.0, 1.0, 3.2])),
            part("crate", cuboid([6.0, 6.0, 0.0], [7.0, 7.0, 1.0])),
        ]),
        remove: Some(vec!["pillar".into()]),
        ..MapUpdate::default()
    };
    for format in [Format::Json, Format::Postcard] {
        let version = write(&store, "hangar", format, &edit).unwrap();
        let state = read(&store, "hangar", format);
        let ids: Vec<&str> = state.obstacles.iter().map(|o| o.id.as_str()).collect();
        assert_eq!(
            (version, ids, state.dimension),
            (state.version, vec!["shelf", "crate"], 3)
        );
    }
    let held = store.get("hangar").unwrap();
    assert_eq!(held.solid_boxes[0].min[2], 3.0);
    let flat = MapUpdate {
        upsert: Some(vec![square("mat")]),
        ..MapUpdate::default()
    };
    let e = store.apply("hangar", flat).unwrap_err();
    assert_eq!(e.code, ErrorCode::BadRequest, "{e}");
    assert!(
        e.message.starts_with(
            "upsert[0] (mat): map \"hangar\" is 3D (dimension 3) and takes [x, y, z] vertices; \
             this has [x, y]"
        ),
        "{e}"
    );
    assert_eq!(
        store.get("hangar").unwrap().state.version,
        held.state.version
    );
}

/// `update` on a fresh store (after `base`, if any) is refused with `code`, its message
/// starting with `field` and holding `says`; the map is left as it was.
fn refused(base: Option<MapUpdate>, update: MapUpdate, code: ErrorCode, field: &str, says: &str) {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    let before = base.map(|b| store.apply("hangar", b).unwrap().version);
    let e = store.apply("hangar", update).unwrap_err();
    assert_eq!(e.code, code, "{field}: {e}");
    assert!(e.message.starts_with(field), "{field}: {e}");
    assert!(e.message.contains(says), "{field}: {e}");
    assert_eq!(
        store.get("hangar").map(|m| m.state.version),
        before,
        "{field}"
    );
}

fn with_obstacle(vertices: Vertices) -> MapUpdate {
    MapUpdate {
        obstacles: Some(vec![part("slab", vertices)]),
        dimension: Some(3),
        ..MapUpdate::default()
    }
}

/// Each bad 3D input refused with its code, naming the field.
#[test]
fn bad_3d_input_is_refused_with_its_code_naming_the_field() {
    let flat = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
    ];
    let mut inside = vec![
        [0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [0.0, 2.0, 0.0],
        [0.0, 0.0, 2.0],
    ];
    inside.push([0.2, 0.2, 0.2]);
    let twice = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 0.0],
    ];
    let mut nan = inside[..4].to_vec();
    nan[2][1] = f64::NAN;
    let mut far = inside[..4].to_vec();
    far[3][2] = 2e5;
    let many: Vec<[f64; 3]> = (0..33).map(|k| [k as f64, (k * k) as f64, 0.0]).collect();
    let slab = "obstacles[0] (slab)";
    use ErrorCode::*;
    let cases: Vec<(MapUpdate, ErrorCode, &str, &str)> = vec![
        (with_obstacle(flat.clone().into()), BadPolygon, slab, "flat"),
        (with_obstacle(inside.into()), BadPolygon, slab, "not convex"),
        (with_obstacle(twice.into()), BadPolygon, slab, "coincide"),
        (
            with_obstacle(vec![[0.0; 3]; 3].into()),
            BadPolygon,
            slab,
            "at least 4",
        ),
        (with_obstacle(nan.into()), NonFinite, slab, "non-finite"),
        (
            with_obstacle(far.into()),
            LimitExceeded,
            slab,
            "beyond the map bound",
        ),
        (
            with_obstacle(many.into()),
            LimitExceeded,
            "obstacles[0].vertices",
            "limit of 32",
        ),
        (
            with_obstacle(square("x").vertices),
            BadRequest,
            slab,
            "map \"hangar\" is 3D (dimension 3) and takes [x, y, z] vertices; this has [x, y]",
        ),
        (
            MapUpdate {
                obstacles: Some(vec![part("slab", cuboid([0.0; 3], [1.0; 3]))]),
                ..MapUpdate::default()
            },
            BadRequest,
            slab,
            "map \"hangar\" is 2D (dimension 2) and takes [x, y] vertices; this has [x, y, z]",
        ),
        (
            MapUpdate {
                shapes: Some(
                    [(
                        "amr".to_string(),
                        vec![[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0]].into(),
                    )]
                    .into(),
                ),
                ..hangar()
            },
            BadRequest,
            "shapes.amr",
            "is 3D (dimension 3) and takes [x, y, z] vertices",
        ),
        (
            MapUpdate {
                shapes: Some([("big".to_string(), cuboid([-6.0; 3], [6.0; 3]))].into()),
                ..hangar()
            },
            LimitExceeded,
            "shapes.big",
            "max_body_radius",
        ),
        (
            MapUpdate {
                shapes: Some([("thin".to_string(), flat.into())].into()),
                ..hangar()
            },
            BadPolygon,
            "shapes.thin",
            "flat",
        ),
        (
            MapUpdate {
                dimension: Some(4),
                ..hangar()
            },
            BadRequest,
            "dimension: 4",
            "2 (the plane, [x, y] vertices) or 3",
        ),
    ];
    for (update, code, field, says) in cases {
        refused(None, update, code, field, says);
    }
}

/// A write that changes a map's dimension replaces all of its obstacles and shapes; one
/// that leaves any of them out is refused, saying which.
#[test]
fn a_change_of_dimension_replaces_everything() {
    let plane = MapUpdate {
        obstacles: Some(vec![square("wall")]),
        shapes: Some(
            [(
                "amr".to_string(),
                vec![[0.1, 0.0], [0.0, 0.1], [-0.1, 0.0]].into(),
            )]
            .into(),
        ),
        ..MapUpdate::default()
    };
    let only_dimension = MapUpdate {
        dimension: Some(3),
        ..MapUpdate::default()
    };
    let without_shapes = MapUpdate {
        shapes: None,
        ..hangar()
    };
    for (update, missing) in [
        (only_dimension, "leaves out \"obstacles\" and \"shapes\""),
        (without_shapes, "leaves out \"shapes\""),
    ] {
        let says = format!("replaces all of its obstacles and shapes, and this one {missing}");
        refused(
            Some(plane.clone()),
            update,
            ErrorCode::BadRequest,
            "dimension: map \"hangar\" is 2D",
            &says,
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    store.apply("hangar", plane.clone()).unwrap();
    assert_eq!(store.apply("hangar", hangar()).unwrap().version, 2);
    assert!(store.get("hangar").unwrap().is_3d());
    let back = MapUpdate {
        dimension: Some(2),
        ..plane
    };
    assert_eq!(store.apply("hangar", back).unwrap().version, 3);
    let held = store.get("hangar").unwrap();
    assert_eq!(
        (
            held.state.dimension,
            held.obstacles.len(),
            held.solids.len()
        ),
        (2, 1, 0)
    );
    // A map without obstacles or shapes changes dimension on its own.
    store
        .apply(
            "empty",
            MapUpdate {
                obstacles: Some(vec![]),
                ..MapUpdate::default()
            },
        )
        .unwrap();
    store
        .apply(
            "empty",
            MapUpdate {
                dimension: Some(3),
                ..MapUpdate::default()
            },
        )
        .unwrap();
    assert!(store.get("empty").unwrap().is_3d());
}

/// A mixed vertex list is refused on decode, saying what a vertex list is.
#[test]
fn a_mixed_vertex_list_is_refused_on_decode() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    let body = br#"{"obstacles": [{"id": "w", "vertices": [[0, 0, 0], [1, 0], [0, 1, 0]]}], "dimension": 3}"#;
    let e = handle_map_write(&store, "hangar", Format::Json, Some(body)).unwrap_err();
    assert_eq!(e.code, ErrorCode::BadRequest);
    assert!(
        e.message.contains("a list of [x, y] or [x, y, z] vertices"),
        "{e}"
    );
}

/// Another replica's 3D map is held to the same checks and installed.
#[test]
fn a_replicas_3d_map_is_installed() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    let mut state = MapState {
        map: "hangar".into(),
        version: 7,
        obstacles: hangar().obstacles.unwrap(),
        dimension: 3,
        ..MapState::default()
    };
    let record = MapRecord::Written(Box::new(state.clone()));
    let record: MapRecord = Format::Postcard
        .decode(&Format::Postcard.encode(&record))
        .unwrap();
    assert_eq!(store.install(record), Ok(true));
    assert_eq!(store.get("hangar").unwrap().state, state);
    state.version = 8;
    state.obstacles.push(square("mat"));
    let e = store
        .install(MapRecord::Written(Box::new(state)))
        .unwrap_err();
    assert!(
        e.message
            .starts_with("obstacles[2] (mat): map \"hangar\" is 3D"),
        "{e}"
    );
}

/// A filter, a batch and an agent on a 3D map are refused `bad_request` until the 3D
/// filter is served; the fleet stays empty.
#[test]
fn filters_batches_and_agents_on_a_3d_map_are_refused_for_now() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    store.apply("hangar", hangar()).unwrap();
    let fleet = Fleet::default();
    let request = FilterRequest {
        shape: ShapeRef::Named("drone".into()),
        model: "single_integrator".into(),
        state: vec![0.0, 0.0],
        u_nom: vec![0.0, 0.0],
        params: None,
        reply: None,
    };
    let not_yet = "map \"hangar\" is 3D: filtering in 3D is not served yet";
    let bytes = Format::Json.encode(&request);
    let e = handle_filter(&store, &fleet, "hangar", "r1", Format::Json, &bytes).unwrap_err();
    assert_eq!(
        (e.code, e.message.as_str()),
        (ErrorCode::BadRequest, not_yet)
    );
    let batch = BatchRequest {
        robots: vec![BatchItem {
            robot: "r1".into(),
            request,
        }],
        deadline_ms: None,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let bytes = Format::Postcard.encode(&batch);
    let e = handle_batch(
        &store,
        &fleet,
        &pool,
        "hangar",
        Format::Postcard,
        &bytes,
        Instant::now(),
    )
    .unwrap_err();
    assert_eq!(
        (e.code, e.message.as_str()),
        (ErrorCode::BadRequest, not_yet)
    );
    let keys = Keys::default();
    let sample = AgentSample {
        shape: vec![[0.2, 0.0], [-0.1, 0.1], [-0.1, -0.1]],
        pose: [0.0, 0.0, 0.0],
        velocity: [0.0, 0.0],
        max_speed: None,
        ttl_s: None,
    };
    let key = keys.agent("hangar", "p1");
    let payload = Format::Json.encode(&sample);
    let e = polycbf_server::agents::take(&store, &fleet, &keys, &key, Format::Json, &payload)
        .unwrap_err();
    assert_eq!(e.code, ErrorCode::BadRequest);
    assert!(
        e.message.contains("is 3D: agents in 3D are not served yet"),
        "{e}"
    );
    // A 3D request shape on a 2D map is refused naming the shape.
    store
        .apply(
            "hall",
            MapUpdate {
                obstacles: Some(vec![square("wall")]),
                ..MapUpdate::default()
            },
        )
        .unwrap();
    let spatial = FilterRequest {
        shape: ShapeRef::Vertices(cuboid([-0.1; 3], [0.1; 3])),
        model: "single_integrator".into(),
        state: vec![5.0, 5.0],
        u_nom: vec![0.0, 0.0],
        params: None,
        reply: None,
    };
    let bytes = Format::Json.encode(&spatial);
    let e = handle_filter(&store, &fleet, "hall", "r1", Format::Json, &bytes).unwrap_err();
    assert_eq!(e.code, ErrorCode::BadRequest);
    assert!(
        e.message
            .starts_with("shape: map \"hall\" is 2D (dimension 2)"),
        "{e}"
    );
}
