//! Filters computed on Zenoh's own thread: the same reply as a worker's, only within the
//! inline allowance, and `status` answered while they arrive.

use std::time::{Duration, Instant};

use polycbf_proto::*;
use polycbf_server::{start, FiltersServed, RunningServer, ServerConfig, INLINE_WORK};
use polycbf_tests::*;
use zenoh::bytes::Encoding;

/// A hall with two boxes, and a field of `n` × `n` small boxes 1 m apart from (10, 10).
fn hall(n: usize) -> MapUpdate {
    hall_with((0..n * n).map(|k| {
        let (i, j) = ((k % n) as f64, (k / n) as f64);
        square(&format!("field-{k}"), 10.0 + i, 10.0 + j, 0.1)
    }))
}

fn request(x: f64, y: f64) -> FilterRequest {
    FilterRequest {
        shape: ShapeRef::Named("tri".into()),
        model: "unicycle".into(),
        state: vec![x, y, 0.1, 0.8],
        u_nom: vec![0.3, 1.0],
        params: None,
        reply: None,
    }
}

/// A server on a free port with `inline_work` as its allowance, and a client session.
async fn server(dir: &std::path::Path, inline_work: usize) -> (RunningServer, zenoh::Session) {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut config = ServerConfig::new(
        ConnectArgs::listen_on(&endpoint).to_config().unwrap(),
        dir.to_path_buf(),
    );
    config.seed_demo = false;
    config.inline_work = inline_work;
    let server = tokio::time::timeout(TIMEOUT, start(config))
        .await
        .expect("server start timed out")
        .unwrap();
    let session = client(port).await;
    let ack: MapAck = get(
        &session,
        &Keys::default().map_write("hall"),
        Some(&hall(10)),
        Format::Json,
    )
    .await
    .unwrap();
    assert_eq!(ack.version, 1);
    (server, session)
}

/// A reply as it arrived: its payload (or the error's), encoding and attachment.
#[derive(Debug, PartialEq)]
struct Arrived {
    ok: bool,
    payload: Vec<u8>,
    encoding: String,
    attachment: Option<Vec<u8>>,
}

async fn ask(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    format: Format,
    attachment: Option<&[u8]>,
) -> Arrived {
    let mut get = session
        .get(key)
        .payload(payload)
        .timeout(Duration::from_secs(5))
        .encoding(Encoding::from(format.encoding()));
    if let Some(a) = attachment {
        get = get.attachment(a.to_vec());
    }
    let replies = tokio::time::timeout(TIMEOUT, get)
        .await
        .expect("get timed out")
        .unwrap();
    let reply = tokio::time::timeout(TIMEOUT, replies.recv_async())
        .await
        .expect("reply timed out")
        .expect("a reply");
    match reply.result() {
        Ok(sample) => Arrived {
            ok: true,
            payload: sample.payload().to_bytes().into_owned(),
            encoding: sample.encoding().to_string(),
            attachment: sample.attachment().map(|a| a.to_bytes().into_owned()),
        },
        Err(err) => Arrived {
            ok: false,
            payload: err.payload().to_bytes().into_owned(),
            encoding: err.encoding().to_string(),
            attachment: None,
        },
    }
}

/// `arrived` with its reply's `compute_us` (the only field that depends on the clock)
/// zeroed and the reply encoded again.
fn timeless(mut arrived: Arrived, format: Format) -> Arrived {
    if arrived.ok {
        let mut reply: FilterReply = format.decode_reply(&arrived.payload).unwrap();
        assert!(reply.compute_us >= 0.0);
        reply.compute_us = 0.0;
        arrived.payload = format.encode(&reply);
    }
    arrived
}

/// The same sequence of filter requests to a server that computes them on Zenoh's thread
/// and to one whose allowance is 0, so that a worker computes each: the same replies,
/// byte for byte but for `compute_us`, with the same encoding and version attachment, in
/// both encodings, with and without a version attachment; a refused request gets the same
/// error. Each server has its own fleet table, so the robot meets the same entries in both.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_inline_filter_answers_as_a_worker_does() {
    let (dir_a, dir_b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (inline, s_inline) = server(dir_a.path(), INLINE_WORK).await;
    let (queued, s_queued) = server(dir_b.path(), 0).await;
    let key = Keys::default().filter("hall", "r1");
    let version = version_attachment();
    let mut bad = request(0.5, 0.2);
    bad.model = "hovercraft".into();
    let mut sent = 0;
    for tick in 0..6 {
        for (format, attachment) in [
            (Format::Postcard, Some(&version[..])),
            (Format::Json, Some(&version[..])),
            (Format::Postcard, None),
            (Format::Json, Some(&b"polycbf/3"[..])),
        ] {
            let x = 0.5 + 0.01 * tick as f64;
            for req in [request(x, 0.2), bad.clone()] {
                let payload = format.encode(&req);
                let a = ask(&s_inline, &key, payload.clone(), format, attachment).await;
                let b = ask(&s_queued, &key, payload, format, attachment).await;
                assert_eq!(timeless(a, format), timeless(b, format), "tick {tick}");
                sent += 1;
            }
        }
    }
    assert_eq!(
        inline.filters_served(),
        FiltersServed {
            inline: sent,
            by_workers: 0
        }
    );
    assert_eq!(
        queued.filters_served(),
        FiltersServed {
            inline: 0,
            by_workers: sent
        }
    );
    inline.stop().await.unwrap();
    queued.stop().await.unwrap();
}

/// A robot in the field of 100 boxes, every one within its reach, asks for more work
/// than the inline allowance: its filter is answered by a worker. One in the open is
/// answered on Zenoh's thread.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_filter_over_the_inline_allowance_goes_to_a_worker() {
    let dir = tempfile::tempdir().unwrap();
    let (server, s) = server(dir.path(), INLINE_WORK).await;
    let crowded = FilterRequest {
        model: "kinematic_unicycle".into(),
        state: vec![14.5, 14.5, 0.1],
        u_nom: vec![0.3, 0.2],
        params: Some(ParamsPatch {
            gamma: Some(0.05),
            ..ParamsPatch::default()
        }),
        ..request(0.0, 0.0)
    };
    let _: FilterReply = get(
        &s,
        &Keys::default().filter("hall", "in-the-field"),
        Some(&crowded),
        Format::Postcard,
    )
    .await
    .unwrap();
    assert_eq!(
        server.filters_served(),
        FiltersServed {
            inline: 0,
            by_workers: 1
        }
    );
    let _: FilterReply = get(
        &s,
        &Keys::default().filter("hall", "in-the-open"),
        Some(&request(0.5, 0.2)),
        Format::Postcard,
    )
    .await
    .unwrap();
    assert_eq!(
        server.filters_served(),
        FiltersServed {
            inline: 1,
            by_workers: 1
        }
    );
    server.stop().await.unwrap();
}

/// Eight robots filtering back to back for 2 s, each answered on Zenoh's thread, while a
/// status probe is sent every 20 ms: every probe is answered within 100 ms (the guarantee
/// of `heavy_batches_are_refused_and_status_stays_answered`), and every filter went
/// inline.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_answers_while_small_filters_arrive_inline() {
    let dir = tempfile::tempdir().unwrap();
    let (server, s) = server(dir.path(), INLINE_WORK).await;
    let until = Instant::now() + Duration::from_secs(2);
    let robots: Vec<_> = (0..8)
        .map(|k| {
            let s = s.clone();
            tokio::spawn(async move {
                let key = Keys::default().filter("hall", &format!("r{k}"));
                let mut answered = 0u64;
                while Instant::now() < until {
                    let _: FilterReply = get(
                        &s,
                        &key,
                        Some(&request(0.5 + 2.0 * k as f64, -3.0)),
                        Format::Postcard,
                    )
                    .await
                    .unwrap();
                    answered += 1;
                }
                answered
            })
        })
        .collect();
    let mut slowest = Duration::ZERO;
    let mut probes = 0;
    while Instant::now() < until {
        let sent = Instant::now();
        let status: StatusReply = get::<(), _>(&s, "polycbf/status", None, Format::Json)
            .await
            .unwrap();
        assert!(status.uptime_s > 0.0);
        slowest = slowest.max(sent.elapsed());
        probes += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut answered = 0;
    for r in robots {
        answered += r.await.unwrap();
    }
    // Nothing else is queued, so every filter finds the queue empty.
    assert_eq!(
        server.filters_served(),
        FiltersServed {
            inline: answered,
            by_workers: 0
        }
    );
    assert!(probes >= 10, "{probes} probes");
    assert!(
        slowest < Duration::from_millis(100),
        "the slowest of {probes} status probes took {slowest:?}"
    );
    server.stop().await.unwrap();
}
