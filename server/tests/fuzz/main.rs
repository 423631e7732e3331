//! Fuzzing on stable, bounded: every request handler over random bytes and over valid
//! requests with their fields broken (NaN, infinities, huge, negative, wrong types, deep
//! nesting, odd names, arrays at and past the limits, postcard cut short or run on), each
//! answer checked by the oracle in `harness.rs`. Then the committed corpus
//! (`fuzz/corpus/{target}/`, the cargo-fuzz targets' own) is replayed, every input that
//! ever failed among it.

mod harness;

use std::path::Path;
use std::sync::OnceLock;

use harness::{Harness, DEMO};
use polycbf_proto::limits::{MAX_BATCH, MAX_OBSTACLES, MAX_PAYLOAD_BYTES, MAX_VERTICES};
use polycbf_proto::{
    AgentSample, BatchItem, BatchRequest, FilterRequest, Format, Geometry, MapLimits, MapUpdate,
    ObstacleSpec, Order, ParamsPatch, ShapeRef, Share, Vertices,
};
use proptest::prelude::*;
use proptest::test_runner::Config;

/// One server for the whole run, as in production: the fleet fills up with the robots and
/// agents earlier cases left, so later filters meet peers and agents.
fn harness() -> &'static Harness {
    static H: OnceLock<Harness> = OnceLock::new();
    H.get_or_init(Harness::new)
}

fn config(cases: u32) -> Config {
    Config {
        cases,
        // Shrinking a failure replays the oracle thousands of times: allowed, bounded.
        max_shrink_iters: 2000,
        ..Config::default()
    }
}

const FORMATS: [Format; 2] = [Format::Json, Format::Postcard];

fn format() -> impl Strategy<Value = Format> {
    prop::sample::select(&FORMATS[..])
}

/// Numbers a careless or hostile client sends.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(-f64::MAX),
        Just(f64::MIN_POSITIVE),
        Just(5e-324),
        Just(0.0),
        Just(-0.0),
        Just(1e300),
        Just(-1e300),
        Just(1e9),
        Just(1e15),
        Just(-1e6),
        Just(1e-300),
        any::<f64>(),
    ]
}

/// `sane`, or one time in `1 / p` a wild number.
fn or_wild(sane: impl Strategy<Value = f64> + 'static, p: u32) -> BoxedStrategy<f64> {
    prop_oneof![p => sane, 1 => wild()].boxed()
}

fn name() -> BoxedStrategy<String> {
    prop_oneof![
        6 => "[a-z][a-z0-9_.-]{0,6}",
        1 => Just(String::new()),
        1 => Just("x".repeat(129)),
        1 => Just("x".repeat(128)),
        1 => "\\PC{0,12}",
        1 => Just("a/b".to_string()),
        1 => Just("*".to_string()),
        1 => Just("..".to_string()),
        1 => Just("$*".to_string()),
    ]
    .boxed()
}

/// A convex polygon about `centre` of radius `r` (mostly), or arbitrary vertices.
fn vertices(centre: [f64; 2], r: std::ops::Range<f64>) -> BoxedStrategy<Vec<[f64; 2]>> {
    let regular =
        (3usize..9, r, 0.0..6.3f64, 0.2..1.0f64).prop_map(move |(n, r, phase, squash)| {
            (0..n)
                .map(|k| {
                    let a = phase + k as f64 * std::f64::consts::TAU / n as f64;
                    [centre[0] + r * a.cos(), centre[1] + squash * r * a.sin()]
                })
                .collect::<Vec<_>>()
        });
    let raw = prop::collection::vec([or_wild(-2.0..2.0, 3), or_wild(-2.0..2.0, 3)], 0..12);
    prop_oneof![
        8 => regular,
        2 => raw,
        1 => Just(vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]),
        1 => Just(vec![[0.0, 0.0], [1.0, 1e-13], [1.0, 0.0]]),
        1 => Just(vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]),
        1 => Just(vec![[0.0, 0.0]; 3]),
        1 => Just(vec![[1e9, 1e9], [-1e9, 1e9], [0.0, -1e9]]),
        1 => Just(vec![[1e9 + 1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]),
        1 => (0..=1usize).prop_map(|extra| {
            (0..MAX_VERTICES + extra)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / (MAX_VERTICES + extra) as f64;
                    [0.3 * a.cos(), 0.3 * a.sin()]
                })
                .collect()
        }),
    ]
    .boxed()
}

fn shape() -> BoxedStrategy<ShapeRef> {
    prop_oneof![
        4 => prop::sample::select(vec!["amr", "tri"]).prop_map(|n| ShapeRef::Named(n.into())),
        1 => name().prop_map(ShapeRef::Named),
        4 => vertices([0.0, 0.0], 0.1..0.6).prop_map(|v| ShapeRef::Vertices(v.into())),
    ]
    .boxed()
}

fn model() -> BoxedStrategy<String> {
    prop_oneof![
        8 => prop::sample::select(vec!["single_integrator", "unicycle", "kinematic_unicycle"])
            .prop_map(String::from),
        1 => "\\PC{0,20}",
    ]
    .boxed()
}

fn bounds() -> BoxedStrategy<Option<Vec<f64>>> {
    prop_oneof![
        4 => Just(None),
        2 => prop::collection::vec(or_wild(-3.0..3.0, 6), 2..=2).prop_map(Some),
        1 => prop::collection::vec(or_wild(-3.0..3.0, 2), 0..18).prop_map(Some),
    ]
    .boxed()
}

fn gain() -> BoxedStrategy<Option<f64>> {
    prop_oneof![3 => Just(None), 2 => (0.01..10.0f64).prop_map(Some), 1 => wild().prop_map(Some)]
        .boxed()
}

fn params() -> BoxedStrategy<Option<ParamsPatch>> {
    let order = prop_oneof![
        3 => Just(None),
        1 => Just(Some(Order::First)),
        2 => (or_wild(0.1..5.0, 6), or_wild(0.1..5.0, 6))
            .prop_map(|(alpha1, alpha2)| Some(Order::High { alpha1, alpha2 })),
    ];
    let share = prop::option::of(prop::sample::select(Share::ALL.to_vec()));
    let geometry = prop::option::of(prop::sample::select(Geometry::ALL.to_vec()));
    let priority = prop::option::of(prop_oneof![
        3 => -10i32..10,
        1 => any::<i32>(),
    ]);
    let way = (share, priority, prop::option::of(any::<bool>()), geometry);
    let patch = (
        (gain(), gain(), gain(), bounds(), bounds()),
        (order, gain(), prop::option::of(any::<bool>()), gain()),
        way,
    )
        .prop_map(
            |(
                (gamma, d_safe, epsilon, u_min, u_max),
                (order, robot_d_safe, peers, ttl),
                (share, priority, keep_right, geometry),
            )| {
                ParamsPatch {
                    gamma,
                    d_safe,
                    epsilon,
                    u_min,
                    u_max,
                    order,
                    robot_d_safe,
                    peers,
                    fleet_ttl_s: ttl,
                    share,
                    priority,
                    keep_right,
                    geometry,
                }
            },
        );
    prop_oneof![1 => Just(None), 2 => patch.prop_map(Some)].boxed()
}

/// A state on the demo warehouse (24 m × 16 m), mostly of the model's length.
fn state(model: &str) -> BoxedStrategy<Vec<f64>> {
    let n = match model {
        "single_integrator" => 2,
        "kinematic_unicycle" => 3,
        _ => 4,
    };
    let sane = (
        or_wild(-1.0..25.0, 12),
        or_wild(-1.0..17.0, 12),
        or_wild(-7.0..7.0, 12),
        or_wild(-3.0..3.0, 12),
    )
        .prop_map(move |(x, y, t, v)| [x, y, t, v][..n].to_vec());
    prop_oneof![
        12 => sane,
        1 => prop::collection::vec(or_wild(0.0..10.0, 2), 0..18),
    ]
    .boxed()
}

fn request() -> BoxedStrategy<FilterRequest> {
    model()
        .prop_flat_map(|m| {
            let u_nom = prop_oneof![
                12 => prop::collection::vec(or_wild(-3.0..3.0, 10), 2..=2),
                1 => prop::collection::vec(or_wild(-3.0..3.0, 2), 0..18),
            ];
            // Any selection of reply parts, now and then an unknown or repeated one.
            let part = prop_oneof![Just("least"), Just("barriers"), Just("colour")];
            let reply = prop::option::of(prop::collection::vec(part.prop_map(String::from), 0..4));
            (Just(m.clone()), shape(), state(&m), u_nom, params(), reply)
        })
        .prop_map(
            |(model, shape, state, u_nom, params, reply)| FilterRequest {
                shape,
                model,
                state,
                u_nom,
                params,
                reply,
            },
        )
        .boxed()
}

/// What is done to an encoded message before it is sent.
#[derive(Debug, Clone)]
enum Mutation {
    None,
    /// Cut to this fraction of its length.
    Truncate(f64),
    /// Followed by these bytes.
    Extend(Vec<u8>),
    /// These bytes overwritten, at fractions of the length.
    Flip(Vec<(f64, u8)>),
    /// A slice of it repeated, at fractions of the length.
    Repeat(f64, f64),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        4 => Just(Mutation::None),
        2 => (0.0..1.0f64).prop_map(Mutation::Truncate),
        1 => prop::collection::vec(any::<u8>(), 1..8).prop_map(Mutation::Extend),
        2 => prop::collection::vec((0.0..1.0f64, any::<u8>()), 1..4).prop_map(Mutation::Flip),
        1 => (0.0..1.0f64, 0.0..1.0f64).prop_map(|(a, b)| Mutation::Repeat(a, b)),
    ]
}

fn mutate(mut bytes: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let at = |f: f64, len: usize| ((f * len as f64) as usize).min(len.saturating_sub(1));
    match m {
        Mutation::None => {}
        Mutation::Truncate(f) => bytes.truncate((f * bytes.len() as f64) as usize),
        Mutation::Extend(more) => bytes.extend(more),
        Mutation::Flip(flips) if !bytes.is_empty() => {
            for &(f, b) in flips {
                let k = at(f, bytes.len());
                bytes[k] = b;
            }
        }
        Mutation::Flip(_) => {}
        Mutation::Repeat(a, b) if !bytes.is_empty() => {
            let (a, b) = (at(*a, bytes.len()), at(*b, bytes.len()));
            let (a, b) = (a.min(b), a.max(b) + 1);
            let slice = bytes[a..b].to_vec();
            bytes.splice(b..b, slice);
        }
        Mutation::Repeat(..) => {}
    }
    bytes
}

/// What a JSON field is replaced with: another type, a number JSON can spell but `f64`
/// cannot hold, deep nesting.
fn json_junk() -> BoxedStrategy<String> {
    prop_oneof![
        Just("null".to_string()),
        Just("true".to_string()),
        Just("\"1.0\"".to_string()),
        Just("{}".to_string()),
        Just("[]".to_string()),
        Just("[1, 2]".to_string()),
        Just("1e999".to_string()),
        Just("-1e999".to_string()),
        Just("123456789012345678901234567890".to_string()),
        Just("-0".to_string()),
        Just("-9223372036854775809".to_string()),
        Just("18446744073709551616".to_string()),
        Just("0.0000000000000000000000000000000000000001e-330".to_string()),
        Just("\"\\ud800\"".to_string()),
        Just("{\"high\": {\"alpha1\": 1}}".to_string()),
        Just("{\"high\": {\"alpha1\": 1, \"alpha2\": 1, \"alpha3\": 1}}".to_string()),
        (1usize..200).prop_map(|d| format!("{}1{}", "[".repeat(d), "]".repeat(d))),
        (1usize..200).prop_map(|d| format!("{}{}", "{\"a\":".repeat(d), "}".repeat(d))),
        Just(format!("[{}0]", "0,".repeat(20))),
    ]
    .boxed()
}

/// `json` with its `k`-th value (of all values, depth first) replaced by `junk`.
fn replace_value(json: &serde_json::Value, k: usize, junk: &str) -> String {
    const MARK: &str = "\u{1}@fuzz@\u{1}";
    fn count(v: &serde_json::Value) -> usize {
        1 + match v {
            serde_json::Value::Array(a) => a.iter().map(count).sum(),
            serde_json::Value::Object(o) => o.values().map(count).sum(),
            _ => 0,
        }
    }
    fn walk(v: &mut serde_json::Value, k: &mut usize) -> bool {
        if *k == 0 {
            *v = serde_json::Value::String(MARK.to_string());
            return true;
        }
        *k -= 1;
        match v {
            serde_json::Value::Array(a) => a.iter_mut().any(|v| walk(v, k)),
            serde_json::Value::Object(o) => o.values_mut().any(|v| walk(v, k)),
            _ => false,
        }
    }
    let mut v = json.clone();
    let mut k = k % count(&v);
    walk(&mut v, &mut k);
    v.to_string()
        .replace(&serde_json::Value::String(MARK.into()).to_string(), junk)
}

fn encode_mutated<T: serde::Serialize>(
    message: &T,
    format: Format,
    m: &Mutation,
    junk: Option<(usize, &str)>,
) -> Vec<u8> {
    match (format, junk) {
        (Format::Json, Some((k, junk))) => {
            let v = serde_json::to_value(message).expect("messages are JSON");
            mutate(replace_value(&v, k, junk).into_bytes(), m)
        }
        _ => mutate(format.encode(message), m),
    }
}

fn junk() -> BoxedStrategy<Option<(usize, String)>> {
    prop_oneof![3 => Just(None), 1 => (any::<usize>(), json_junk()).prop_map(Some)].boxed()
}

fn robot_name() -> BoxedStrategy<String> {
    prop_oneof![4 => prop::sample::select(vec!["r0", "r1", "r2", "r3"]).prop_map(String::from), 1 => name()]
        .boxed()
}

proptest! {
    #![proptest_config(config(4000))]

    /// Arbitrary bytes to every entry point, in both formats.
    #[test]
    fn random_bytes_are_answered(
        bytes in prop::collection::vec(any::<u8>(), 0..300),
        format in format(),
    ) {
        let h = harness();
        harness::decode(format, &bytes);
        h.filter(DEMO, "r-bytes", format, &bytes);
        h.batch(DEMO, format, &bytes);
        h.map_write("bytes", format, Some(&bytes));
        h.map_read(DEMO, format, Some(&bytes));
        h.agent(DEMO, "a-bytes", format, &bytes);
    }

    /// Valid-looking JSON texts cut anywhere, and JSON texts built from a byte alphabet of
    /// JSON's own punctuation.
    #[test]
    fn json_shaped_bytes_are_answered(
        bytes in prop::collection::vec(
            prop::sample::select(b"{}[]\":,0123456789.eE-+ tfnalsu".to_vec()), 0..120),
    ) {
        let h = harness();
        harness::decode(Format::Json, &bytes);
        h.filter(DEMO, "r-json", Format::Json, &bytes);
        h.batch(DEMO, Format::Json, &bytes);
    }
}

proptest! {
    #![proptest_config(config(6000))]

    /// Filter requests with broken fields, mutated on the wire.
    #[test]
    fn filter_requests_are_answered(
        request in request(),
        format in format(),
        m in mutation(),
        junk in junk(),
        robot in robot_name(),
        map in prop_oneof![9 => Just(DEMO.to_string()), 1 => name()],
    ) {
        let bytes = encode_mutated(&request, format, &m, junk.as_ref().map(|(k, j)| (*k, j.as_str())));
        harness().filter(&map, &robot, format, &bytes);
    }
}

proptest! {
    #![proptest_config(config(1500))]

    /// Batches of broken requests, odd and repeated robot names, wild deadlines.
    #[test]
    fn batches_are_answered(
        items in prop::collection::vec((robot_name(), request()), 0..10),
        deadline in prop_oneof![3 => Just(None), 1 => (1.0..1000.0f64).prop_map(Some), 1 => wild().prop_map(Some)],
        format in format(),
        m in prop_oneof![4 => Just(Mutation::None), 1 => mutation()],
        junk in junk(),
    ) {
        let batch = BatchRequest {
            robots: items.into_iter().map(|(robot, request)| BatchItem { robot, request }).collect(),
            deadline_ms: deadline,
        };
        let bytes = encode_mutated(&batch, format, &m, junk.as_ref().map(|(k, j)| (*k, j.as_str())));
        harness().batch(DEMO, format, &bytes);
    }
}

fn obstacle() -> BoxedStrategy<ObstacleSpec> {
    let centre = (0.0..10.0f64, 0.0..10.0f64);
    (prop_oneof![4 => "o[0-9]", 1 => name()], centre)
        .prop_flat_map(|(id, (x, y))| (Just(id), vertices([x, y], 0.2..2.0)))
        .prop_map(|(id, vertices)| ObstacleSpec {
            id,
            vertices: vertices.into(),
        })
        .boxed()
}

fn map_update() -> BoxedStrategy<MapUpdate> {
    let shapes = prop::collection::btree_map(
        prop_oneof![4 => prop::sample::select(vec!["amr", "tri"]).prop_map(String::from), 1 => name()],
        vertices([0.0, 0.0], 0.1..0.6).prop_map(Vertices::from),
        0..3,
    );
    let obstacles = prop::collection::vec(obstacle(), 0..6);
    let limits = (
        or_wild(0.3..150.0, 6),
        or_wild(0.0..1500.0, 6),
        or_wild(0.0..1500.0, 6),
    )
        .prop_map(
            |(max_body_radius, max_robot_speed, max_agent_speed)| MapLimits {
                max_body_radius,
                max_robot_speed,
                max_agent_speed,
            },
        );
    (
        prop::option::weighted(0.7, obstacles.clone()),
        params(),
        prop::option::weighted(0.5, shapes),
        prop::option::weighted(0.2, limits),
        prop::option::weighted(0.2, obstacles),
        prop::option::weighted(
            0.2,
            prop::collection::vec(prop_oneof!["o[0-9]", name()], 0..3),
        ),
        prop::bool::weighted(0.05),
    )
        .prop_map(
            |(obstacles, defaults, shapes, limits, upsert, remove, delete)| MapUpdate {
                obstacles,
                defaults,
                shapes,
                limits,
                upsert,
                remove,
                delete,
                dimension: None,
            },
        )
        .boxed()
}

proptest! {
    #![proptest_config(config(1500))]

    /// Map writes with broken polygons and defaults, then robots filtered on what was
    /// stored.
    #[test]
    fn map_writes_are_answered_and_filtered_on(
        update in map_update(),
        format in format(),
        m in prop_oneof![4 => Just(Mutation::None), 1 => mutation()],
        junk in junk(),
        map in prop_oneof![6 => Just("scratch".to_string()), 1 => name().prop_filter("not the demo map", |n| n != DEMO)],
        requests in prop::collection::vec(request(), 1..4),
    ) {
        let h = harness();
        let bytes = encode_mutated(&update, format, &m, junk.as_ref().map(|(k, j)| (*k, j.as_str())));
        h.map_write(&map, format, Some(&bytes));
        h.map_read(&map, format, None);
        for (k, r) in requests.iter().enumerate() {
            h.filter(&map, &format!("w{k}"), format, &format.encode(r));
        }
    }

    /// Agent samples with broken shapes and numbers on odd keys, then robots filtered
    /// among the agents taken.
    #[test]
    fn agent_samples_are_taken_or_counted(
        shape in vertices([0.0, 0.0], 0.1..0.8),
        pose in [or_wild(0.0..24.0, 6), or_wild(0.0..16.0, 6), or_wild(-4.0..4.0, 6)],
        velocity in [or_wild(-2.0..2.0, 6), or_wild(-2.0..2.0, 6)],
        max_speed in prop_oneof![2 => Just(None), 1 => (0.0..5.0f64).prop_map(Some), 1 => wild().prop_map(Some)],
        ttl in prop_oneof![2 => Just(None), 1 => (0.0..5.0f64).prop_map(Some), 1 => wild().prop_map(Some)],
        agent in prop_oneof![4 => prop::sample::select(vec!["a0", "a1", "a2"]).prop_map(String::from), 1 => name()],
        map in prop_oneof![9 => Just(DEMO.to_string()), 1 => name()],
        format in format(),
        m in prop_oneof![4 => Just(Mutation::None), 1 => mutation()],
        junk in junk(),
        near in request(),
    ) {
        let h = harness();
        let sample = AgentSample { shape, pose, velocity, max_speed, ttl_s: ttl };
        let bytes = encode_mutated(&sample, format, &m, junk.as_ref().map(|(k, j)| (*k, j.as_str())));
        if h.agent(&map, &agent, format, &bytes) && map == DEMO {
            // A robot just beside the agent, so that its barrier is in the reply.
            let mut near = near;
            if near.state.len() >= 2 && pose[0].is_finite() {
                near.state[0] = pose[0] + 1.0;
                near.state[1] = pose[1];
            }
            h.filter(DEMO, "r-agent", format, &format.encode(&near));
        }
    }
}

proptest! {
    #![proptest_config(config(5000))]

    /// The polygon constructor on its own.
    #[test]
    fn polygons_are_built_or_refused(v in vertices([0.0, 0.0], 1e-9..1e9)) {
        harness::polygon(&v);
    }
}

/// Messages at and just past every limit.
#[test]
fn messages_at_the_limits_are_answered() {
    let h = harness();
    let robot = FilterRequest {
        shape: ShapeRef::Named("amr".into()),
        model: "kinematic_unicycle".into(),
        state: vec![2.0, 1.6, 0.0],
        u_nom: vec![0.8, 0.0],
        params: None,
        reply: None,
    };
    for n in [MAX_BATCH, MAX_BATCH + 1] {
        let batch = BatchRequest {
            robots: (0..n)
                .map(|k| BatchItem {
                    robot: format!("b{k}"),
                    request: FilterRequest {
                        state: vec![
                            1.0 + (k % 64) as f64 * 0.35,
                            1.6 + (k / 64) as f64 * 0.01,
                            0.0,
                        ],
                        ..robot.clone()
                    },
                })
                .collect(),
            deadline_ms: Some(60_000.0),
        };
        for format in FORMATS {
            h.batch(DEMO, format, &format.encode(&batch));
        }
    }
    for n in [MAX_OBSTACLES, MAX_OBSTACLES + 1] {
        let update = MapUpdate {
            obstacles: Some(
                (0..n)
                    .map(|k| ObstacleSpec {
                        id: format!("o{k}"),
                        vertices: (0..MAX_VERTICES)
                            .map(|j| {
                                let a = j as f64 * std::f64::consts::TAU / MAX_VERTICES as f64;
                                let (x, y) = ((k % 64) as f64 * 3.0, (k / 64) as f64 * 3.0);
                                [x + a.cos(), y + a.sin()]
                            })
                            .collect(),
                    })
                    .collect(),
            ),
            ..MapUpdate::default()
        };
        for format in FORMATS {
            h.map_write("limits", format, Some(&format.encode(&update)));
            h.filter("limits", "r", format, &format.encode(&robot));
        }
    }
    let huge = vec![b' '; MAX_PAYLOAD_BYTES + 1];
    for format in FORMATS {
        h.filter(DEMO, "r", format, &huge);
        h.batch(DEMO, format, &huge);
        h.map_write("limits", format, Some(&huge));
        h.agent(DEMO, "a", format, &huge);
        h.map_write("limits", format, None);
    }
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    h.filter(DEMO, "r", Format::Json, deep.as_bytes());
    h.batch(DEMO, Format::Json, deep.as_bytes());
}

/// Every input of the committed corpus, through its target.
#[test]
fn the_corpus_replays() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
    let mut replayed = 0;
    for dir in std::fs::read_dir(&root).expect("the corpus directory") {
        let dir = dir.expect("a corpus entry").path();
        let target = dir.file_name().unwrap().to_string_lossy().to_string();
        assert!(
            harness::TARGETS.contains(&target.as_str()),
            "{target:?} is no fuzz target"
        );
        for file in std::fs::read_dir(&dir).expect("a target's corpus") {
            let path = file.expect("a corpus file").path();
            let bytes = std::fs::read(&path).expect("a corpus input");
            eprintln!("{}", path.display());
            harness().run(&target, &bytes);
            replayed += 1;
        }
    }
    assert!(replayed > 0, "the corpus is empty");
}

/// A finite but huge reach (`epsilon` 1e300 makes the neighbour horizon 1e300 m) spans
/// more grid cells than an `i64` counts: the neighbour search's cell count overflowed, a
/// panic in debug builds and, wrapped to 0 in release, a loop over 2^128 cells once the map
/// had any other robot or agent. Alone, and in a batch.
#[test]
fn a_huge_reach_does_not_overflow_the_neighbour_search() {
    let h = Harness::new();
    let robot = |x: f64, epsilon: Option<f64>| FilterRequest {
        shape: ShapeRef::Named("amr".into()),
        model: "kinematic_unicycle".into(),
        state: vec![x, 1.6, 0.0],
        u_nom: vec![0.8, 0.0],
        params: Some(ParamsPatch {
            epsilon,
            ..ParamsPatch::default()
        }),
        reply: None,
    };
    for format in FORMATS {
        let other = format.encode(&robot(5.0, None));
        assert!(h.filter(DEMO, "other", format, &other).is_some());
        let far = format.encode(&robot(2.0, Some(1e300)));
        h.filter(DEMO, "far", format, &far);
        let batch = BatchRequest {
            robots: vec![
                BatchItem {
                    robot: "b0".into(),
                    request: robot(2.0, Some(1e300)),
                },
                BatchItem {
                    robot: "b1".into(),
                    request: robot(8.0, None),
                },
            ],
            deadline_ms: None,
        };
        let reply = h
            .batch(DEMO, format, &format.encode(&batch))
            .expect("answered");
        assert_eq!(reply.results.len(), 2);
    }
}

/// Writes the seed corpus: one valid input per target and format, and every input that
/// failed. `cargo test -p polycbf-server --test fuzz -- --ignored write_seed_corpus`.
#[test]
#[ignore]
fn write_seed_corpus() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
    let filter = FilterRequest {
        shape: ShapeRef::Named("amr".into()),
        model: "kinematic_unicycle".into(),
        state: vec![2.0, 1.6, 0.0],
        u_nom: vec![0.8, 0.3],
        params: None,
        reply: None,
    };
    let unicycle = FilterRequest {
        shape: ShapeRef::Vertices(vec![[0.3, 0.0], [-0.2, 0.2], [-0.2, -0.2]].into()),
        model: "unicycle".into(),
        state: vec![3.0, 1.6, 0.5, 0.4],
        u_nom: vec![1.0, 0.5],
        params: Some(ParamsPatch {
            gamma: Some(1.5),
            d_safe: Some(0.1),
            order: Some(Order::High {
                alpha1: 1.0,
                alpha2: 2.0,
            }),
            u_min: Some(vec![-2.0, -3.0]),
            u_max: Some(vec![2.0, 3.0]),
            ..ParamsPatch::default()
        }),
        reply: None,
    };
    let huge_reach = FilterRequest {
        params: Some(ParamsPatch {
            epsilon: Some(1e300),
            ..ParamsPatch::default()
        }),
        ..filter.clone()
    };
    let batch = |requests: &[&FilterRequest]| BatchRequest {
        robots: requests
            .iter()
            .enumerate()
            .map(|(k, r)| BatchItem {
                robot: format!("s{k}"),
                request: (*r).clone(),
            })
            .collect(),
        deadline_ms: Some(50.0),
    };
    let update = MapUpdate {
        obstacles: Some(vec![ObstacleSpec {
            id: "box".into(),
            vertices: vec![[4.0, 0.0], [5.0, 0.0], [5.0, 1.0], [4.0, 1.0]].into(),
        }]),
        ..MapUpdate::default()
    };
    let agent = AgentSample {
        shape: vec![[0.3, 0.0], [0.0, 0.3], [-0.3, 0.0], [0.0, -0.3]],
        pose: [6.0, 1.6, 0.0],
        velocity: [-0.5, 0.0],
        max_speed: Some(1.0),
        ttl_s: Some(0.5),
    };
    let mut seeds: Vec<(String, &str, Vec<u8>)> = Vec::new();
    for (format, suffix) in [(Format::Json, "json"), (Format::Postcard, "postcard")] {
        let mut seed = |target: &str, name: &'static str, bytes: Vec<u8>| {
            seeds.push((format!("{target}_{suffix}"), name, bytes));
        };
        seed("decode", "filter", format.encode(&filter));
        seed("decode", "map-update", format.encode(&update));
        seed("filter", "amr", format.encode(&filter));
        seed("filter", "unicycle-high-order", format.encode(&unicycle));
        seed("filter", "huge-reach", format.encode(&huge_reach));
        seed("batch", "two", format.encode(&batch(&[&filter, &unicycle])));
        seed(
            "batch",
            "huge-reach",
            format.encode(&batch(&[&huge_reach, &filter])),
        );
        seed("map_write", "box", format.encode(&update));
        seed("agent", "diamond", format.encode(&agent));
    }
    seeds.push(("map_read".into(), "empty", Vec::new()));
    let square: Vec<u8> = [[0.0f64, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    seeds.push(("polygon".into(), "square", square));
    for (target, name, bytes) in seeds {
        let dir = root.join(target);
        std::fs::create_dir_all(&dir).expect("a corpus directory");
        std::fs::write(dir.join(name), bytes).expect("a seed");
    }
}
