//! The map store across restarts: what it loads, what it sets aside, and that versions
//! never go back (issue #15).

use std::fs;
use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use polycbf_proto::{MapRecord, MapState, MapUpdate};
use polycbf_server::store::{precedence, MapStore, QUARANTINE_DIR};

/// A replace-all write whose one obstacle is named `tag`.
fn write(store: &MapStore, map: &str, tag: &str) -> u64 {
    let update: MapUpdate = serde_json::from_str(&format!(
        r#"{{"obstacles": [{{"id": "{tag}", "vertices": [[0, 0], [1, 0], [0, 1]]}}]}}"#
    ))
    .unwrap();
    store.apply(map, update).unwrap().version
}

fn tag(store: &MapStore, map: &str) -> String {
    store.get(map).expect("the map is held").state.obstacles[0]
        .id
        .clone()
}

/// The names in the quarantine folder.
fn quarantine(dir: &Path) -> Vec<String> {
    let Ok(entries) = fs::read_dir(dir.join(QUARANTINE_DIR)) else {
        return Vec::new();
    };
    let mut names: Vec<String> = entries
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    names
}

/// Opens the store on another thread, so that a start-up that hangs fails the test.
fn open_within_10s(dir: &Path) -> MapStore {
    let (tx, rx) = mpsc::channel();
    let dir = dir.to_path_buf();
    // A send after the wait has given up has no one to tell.
    std::thread::spawn(move || {
        let _ = tx.send(MapStore::open(&dir).unwrap());
    });
    rx.recv_timeout(Duration::from_secs(10))
        .expect("opening the store hung")
}

#[test]
fn maps_reload_with_their_version_and_go_on_one_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    for k in 1..=3 {
        assert_eq!(write(&store, "a", &format!("w{k}")), k);
    }
    drop(store);
    let store = MapStore::open(dir.path()).unwrap();
    assert_eq!(tag(&store, "a"), "w3");
    assert_eq!(write(&store, "a", "w4"), 4);
    assert!(store.quarantined().is_empty());
}

/// `cp warehouse.json warehouse.bak.json` at v3, then v4 acknowledged: v4 comes back,
/// whatever order the directory lists the files in.
#[test]
fn a_stale_copy_under_another_name_is_set_aside() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    for k in 1..=3 {
        write(&store, "warehouse", &format!("w{k}"));
    }
    let file = dir.path().join("warehouse.json");
    fs::copy(&file, dir.path().join("warehouse.bak.json")).unwrap();
    fs::copy(&file, dir.path().join("0warehouse.json")).unwrap();
    assert_eq!(write(&store, "warehouse", "w4"), 4);
    drop(store);

    let store = MapStore::open(dir.path()).unwrap();
    let map = store.get("warehouse").unwrap();
    assert_eq!(
        (map.state.version, tag(&store, "warehouse").as_str()),
        (4, "w4")
    );
    assert!(store.get("warehouse.bak").is_none());
    assert_eq!(store.quarantined().len(), 2);
    let q = quarantine(dir.path());
    assert!(q[0].starts_with("0warehouse.json."), "{q:?}");
    assert!(q[1].starts_with("warehouse.bak.json."), "{q:?}");
    assert!(store.quarantined()[1]
        .reason
        .contains("holds map \"warehouse\""));
}

/// A map's file renamed to another map's name: neither map is loaded from it, and the
/// map it holds goes on above its last version when written again.
#[test]
fn a_file_naming_another_map_is_set_aside_and_versions_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    for k in 1..=5 {
        write(&store, "a", &format!("w{k}"));
    }
    drop(store);
    fs::rename(dir.path().join("a.json"), dir.path().join("b.json")).unwrap();

    let store = MapStore::open(dir.path()).unwrap();
    assert!(store.is_empty());
    assert_eq!(store.quarantined().len(), 1);
    assert!(write(&store, "a", "again") > 5);
}

#[test]
fn a_fifo_a_directory_and_a_symlink_are_set_aside_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    write(&store, "real", "w1");
    drop(store);
    let made = std::process::Command::new("mkfifo")
        .arg(dir.path().join("x.json"))
        .status()
        .unwrap();
    assert!(made.success());
    fs::create_dir(dir.path().join("d.json")).unwrap();
    std::os::unix::fs::symlink(dir.path().join("real.json"), dir.path().join("s.json")).unwrap();

    let store = open_within_10s(dir.path());
    let mut reasons: Vec<&str> = store
        .quarantined()
        .iter()
        .map(|q| q.reason.as_str())
        .collect();
    reasons.sort();
    assert_eq!(
        reasons,
        [
            "not a regular file (a FIFO)",
            "not a regular file (a directory)",
            "not a regular file (a symbolic link)",
        ]
    );
    assert_eq!(tag(&store, "real"), "w1");
    assert_eq!(quarantine(dir.path()).len(), 3);
}

/// What a kill -9 between create and rename leaves behind.
#[test]
fn leftover_temporary_files_are_set_aside() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    write(&store, "a", "w1");
    drop(store);
    fs::write(dir.path().join(".a.json.tmp"), "{\"checksum\":\"crc3").unwrap();
    fs::write(dir.path().join(".a.version.tmp"), "").unwrap();

    let store = MapStore::open(dir.path()).unwrap();
    assert_eq!(tag(&store, "a"), "w1");
    assert_eq!(store.quarantined().len(), 2);
    assert!(!dir.path().join(".a.json.tmp").exists());
    assert_eq!(MapStore::open(dir.path()).unwrap().quarantined().len(), 0);
}

/// One digit of a vertex changed: the file still parses, and is not loaded.
#[test]
fn a_flipped_digit_is_caught_by_the_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    write(&store, "a", "w1");
    drop(store);
    let file = dir.path().join("a.json");
    let text = fs::read_to_string(&file).unwrap();
    let flipped = text.replacen("1.0", "7.0", 1);
    assert_ne!(text, flipped);
    fs::write(&file, flipped).unwrap();

    let store = MapStore::open(dir.path()).unwrap();
    assert!(store.get("a").is_none());
    assert!(store.quarantined()[0].reason.contains("checksum mismatch"));
}

/// The hostile tester's case: a corrupt file, then a replace-all, recreated the map at
/// version 1.
#[test]
fn after_a_corrupt_file_the_next_write_is_above_every_acknowledged_version() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    for k in 1..=4 {
        write(&store, "a", &format!("w{k}"));
    }
    drop(store);
    let file = dir.path().join("a.json");
    let bytes = fs::read(&file).unwrap();
    fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();

    let store = MapStore::open(dir.path()).unwrap();
    assert!(store.get("a").is_none());
    let v = write(&store, "a", "after");
    assert!(v > 4, "version {v} is not above the acknowledged 4");
    drop(store);
    // And it stays so after another restart, the record having moved on with it.
    let store = MapStore::open(dir.path()).unwrap();
    assert_eq!(store.get("a").unwrap().state.version, v);
    assert_eq!(write(&store, "a", "next"), v + 1);
}

/// A file written before files were sealed is loaded, with a warning, and sealed.
#[test]
fn an_unsealed_map_file_is_loaded_and_rewritten_sealed() {
    let dir = tempfile::tempdir().unwrap();
    let state: MapState = serde_json::from_str(
        r#"{"map": "old", "version": 7, "obstacles": [{"id": "o", "vertices": [[0, 0], [1, 0], [0, 1]]}],
            "defaults": {}, "shapes": {}}"#,
    )
    .unwrap();
    fs::write(
        dir.path().join("old.json"),
        serde_json::to_vec(&state).unwrap(),
    )
    .unwrap();

    let store = MapStore::open(dir.path()).unwrap();
    assert_eq!(store.get("old").unwrap().state, state);
    let text = fs::read_to_string(dir.path().join("old.json")).unwrap();
    assert!(text.starts_with("{\"checksum\":\"crc32:"), "{text}");
    assert_eq!(write(&store, "old", "w8"), 8);
}

/// A map file whose content fails validation (here a non-convex obstacle) is set aside.
#[test]
fn an_invalid_map_is_set_aside() {
    let dir = tempfile::tempdir().unwrap();
    let state: MapState = serde_json::from_str(
        r#"{"map": "bad", "version": 2, "obstacles": [{"id": "o", "vertices": [[0, 0], [2, 0], [1, 0.1], [1, 2]]}],
            "defaults": {}, "shapes": {}}"#,
    )
    .unwrap();
    fs::write(
        dir.path().join("bad.json"),
        serde_json::to_vec(&state).unwrap(),
    )
    .unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    assert!(store.is_empty());
    assert!(store.quarantined()[0].reason.starts_with("not a valid map"));
}

/// A deleted map's version record stays: written again, it goes on above every version
/// it had, so no replica mistakes an old state of it for the new one. The deletion is
/// held as a record one past the last version.
#[test]
fn a_deleted_map_goes_on_above_its_versions() {
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    write(&store, "a", "w1");
    write(&store, "a", "w2");
    let delete: MapUpdate = serde_json::from_str(r#"{"delete": true}"#).unwrap();
    store.apply("a", delete).unwrap();
    assert!(dir.path().join("a.version").exists());
    assert_eq!(
        store.record("a"),
        Some(MapRecord::Deleted {
            map: "a".into(),
            version: 3
        })
    );
    assert!(write(&store, "a", "new") > 3);
    drop(store);
    let store = MapStore::open(dir.path()).unwrap();
    assert!(write(&store, "a", "again") > 3);
}

/// Records from another replica: a newer state is taken, checked and put on disk; an
/// older or equal one is not; two states of one version end the same whichever arrives
/// first; a deletion beats a state of its version; an invalid state is refused whole.
#[test]
fn replicas_records_are_taken_by_precedence() {
    let (one, other) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (a, b) = (
        MapStore::open(one.path()).unwrap(),
        MapStore::open(other.path()).unwrap(),
    );
    write(&a, "m", "base");
    assert!(b.install(a.record("m").unwrap()).unwrap());
    assert!(
        !b.install(a.record("m").unwrap()).unwrap(),
        "equal: not taken"
    );
    // Both write version 2 from version 1, concurrently.
    write(&a, "m", "from-a");
    write(&b, "m", "from-b");
    let (ra, rb) = (a.record("m").unwrap(), b.record("m").unwrap());
    assert_eq!((ra.version(), rb.version()), (2, 2));
    a.install(rb.clone()).unwrap();
    b.install(ra.clone()).unwrap();
    assert_eq!(a.record("m"), b.record("m"), "both end the same");
    let winner = if precedence(&ra) > precedence(&rb) {
        ra
    } else {
        rb
    };
    assert_eq!(a.record("m"), Some(winner));
    // Survives a restart of the one that took it.
    drop(b);
    let b = MapStore::open(other.path()).unwrap();
    assert_eq!(a.record("m"), b.record("m"));
    // An older state never replaces a newer one.
    write(&a, "m", "v3");
    let v3 = a.record("m").unwrap();
    assert!(!a
        .install(MapRecord::Written(Box::new(MapState {
            version: 1,
            ..state_of(&v3)
        })))
        .unwrap());
    // A deletion of version 4 beats a state of version 4.
    let mut v4 = state_of(&v3);
    v4.version = 4;
    let deletion = MapRecord::Deleted {
        map: "m".into(),
        version: 4,
    };
    assert!(b.install(deletion.clone()).unwrap());
    assert!(b.get("m").is_none());
    assert!(!b.install(MapRecord::Written(Box::new(v4.clone()))).unwrap());
    assert!(a.install(MapRecord::Written(Box::new(v4))).unwrap());
    assert!(a.install(deletion).unwrap());
    assert_eq!(a.record("m"), b.record("m"));
    // An invalid state is refused and changes nothing.
    let mut bad = state_of(&v3);
    bad.version = 9;
    bad.obstacles[0].vertices = vec![[0.0, 0.0], [1.0, 0.0]].into();
    assert!(a.install(MapRecord::Written(Box::new(bad))).is_err());
    assert!(a.get("m").is_none());
}

fn state_of(record: &MapRecord) -> MapState {
    match record {
        MapRecord::Written(s) => (**s).clone(),
        MapRecord::Deleted { .. } => panic!("not a state"),
    }
}

/// Updates the store refuses whole, each with the code and the field its error names:
/// defaults and limits out of range (`bad_params`), geometry beyond a bound
/// (`limit_exceeded`). A map file holding the same is set aside at start-up.
#[test]
fn bad_defaults_limits_and_coordinates_are_refused_on_write_and_on_load() {
    let square = r#"[{"id": "o", "vertices": [[0, 0], [1, 0], [0, 1]]}]"#;
    let cases = [
        (
            r#""defaults": {"u_min": [1, -1], "u_max": [0, 1]}"#,
            "bad_params",
            "defaults.u_min[0] = 1 is above u_max[0]",
        ),
        (
            r#""defaults": {"u_max": [1, 1e300]}"#,
            "bad_params",
            "defaults.u_max[1]",
        ),
        (
            r#""defaults": {"u_min": [-1e4]}"#,
            "bad_params",
            "defaults.u_min[0]",
        ),
        (
            r#""defaults": {"gamma": 0}"#,
            "bad_params",
            "defaults.gamma",
        ),
        (
            r#""defaults": {"d_safe": -1}"#,
            "bad_params",
            "defaults.d_safe",
        ),
        (
            r#""defaults": {"epsilon": 1e300}"#,
            "bad_params",
            "defaults.epsilon",
        ),
        (
            r#""defaults": {"order": {"high": {"alpha1": -1, "alpha2": 2}}}"#,
            "bad_params",
            "defaults.alpha1",
        ),
        (
            r#""defaults": {"robot_d_safe": 1e300}"#,
            "bad_params",
            "defaults.robot_d_safe",
        ),
        (
            r#""defaults": {"fleet_ttl_s": 0}"#,
            "bad_params",
            "defaults.fleet_ttl_s",
        ),
        (
            r#""defaults": {"u_min": [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]}"#,
            "limit_exceeded",
            "defaults.u_min",
        ),
        (
            r#""limits": {"max_body_radius": 0}"#,
            "bad_params",
            "limits.max_body_radius",
        ),
        (
            r#""limits": {"max_body_radius": 101}"#,
            "bad_params",
            "limits.max_body_radius",
        ),
        (
            r#""limits": {"max_robot_speed": 1e9}"#,
            "bad_params",
            "limits.max_robot_speed",
        ),
        (
            r#""limits": {"max_agent_speed": -1}"#,
            "bad_params",
            "limits.max_agent_speed",
        ),
        (
            r#""shapes": {"big": [[6, 0], [0, 1], [0, -1]]}"#,
            "limit_exceeded",
            "shapes.big",
        ),
    ];
    for (field, code, named) in cases {
        let json = format!(r#"{{"obstacles": {square}, {field}}}"#);
        let refused = |e: &str| assert!(e.contains(code) && e.contains(named), "{json}: {e}");

        let dir = tempfile::tempdir().unwrap();
        let store = MapStore::open(dir.path()).unwrap();
        let update: MapUpdate = serde_json::from_str(&json).unwrap();
        refused(&store.apply("m", update.clone()).unwrap_err().to_string());
        assert!(store.get("m").is_none(), "{json}: nothing stored");
        drop(store);

        let state = MapState {
            map: "m".into(),
            version: 1,
            obstacles: update.obstacles.unwrap(),
            defaults: update.defaults.unwrap_or_default(),
            shapes: update.shapes.unwrap_or_default(),
            limits: update.limits.unwrap_or_default(),
            dimension: 2,
        };
        fs::write(
            dir.path().join("m.json"),
            serde_json::to_vec(&state).unwrap(),
        )
        .unwrap();
        let store = MapStore::open(dir.path()).unwrap();
        assert!(store.get("m").is_none(), "{json}: not loaded");
        refused(&store.quarantined()[0].reason);
    }
}

/// A vertex beyond the map bound is `limit_exceeded`, in a replace-all and in an upsert;
/// a shape is held to the map's own `max_body_radius`.
#[test]
fn obstacles_stay_within_the_map_bound_and_shapes_within_the_body_radius() {
    use polycbf_proto::limits::MAX_MAP_COORDINATE;
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    let c = MAX_MAP_COORDINATE;
    let update = |vertices: Vec<[f64; 2]>, upsert: bool| {
        let o = vec![polycbf_proto::ObstacleSpec {
            id: "edge".into(),
            vertices: vertices.into(),
        }];
        if upsert {
            MapUpdate {
                upsert: Some(o),
                ..MapUpdate::default()
            }
        } else {
            MapUpdate {
                obstacles: Some(o),
                ..MapUpdate::default()
            }
        }
    };
    let at_bound = vec![[-c, -c], [c, -c], [c, c]];
    assert_eq!(
        store.apply("m", update(at_bound, false)).unwrap().version,
        1
    );
    for (upsert, field) in [(false, "obstacles[0] (edge)"), (true, "upsert[0] (edge)")] {
        let beyond = vec![[-c, -c], [c * 1.01, -c], [c, c]];
        let e = store.apply("m", update(beyond, upsert)).unwrap_err();
        assert_eq!(e.code.as_str(), "limit_exceeded", "{e}");
        assert!(
            e.message.starts_with(field) && e.message.contains("vertex 1"),
            "{e}"
        );
    }
    let wide: MapUpdate = serde_json::from_str(
        r#"{"shapes": {"big": [[6, 0], [0, 1], [0, -1]]}, "limits": {"max_body_radius": 10}}"#,
    )
    .unwrap();
    assert_eq!(store.apply("m", wide).unwrap().version, 2);
}

/// Obstacle ids and shape names that would read as something else in a key, a log line
/// or a page are refused in a write and in a file at start-up.
#[test]
fn hostile_names_are_refused_on_write_and_on_load() {
    for name in ["*", "a/b", "a b", "a\nb", "a\u{202E}b", "<script>"] {
        let dir = tempfile::tempdir().unwrap();
        let store = MapStore::open(dir.path()).unwrap();
        let triangle = vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
        let obstacle = |id: &str| polycbf_proto::ObstacleSpec {
            id: id.into(),
            vertices: triangle.clone().into(),
        };
        let named = MapUpdate {
            obstacles: Some(vec![obstacle(name)]),
            ..MapUpdate::default()
        };
        let shaped = MapUpdate {
            obstacles: Some(vec![obstacle("wall")]),
            shapes: Some([(name.to_string(), triangle.clone().into())].into()),
            ..MapUpdate::default()
        };
        for update in [named.clone(), shaped.clone()] {
            let e = store.apply("m", update).unwrap_err();
            assert_eq!(e.code.as_str(), "bad_request", "{name:?}: {e}");
        }
        store
            .apply("m", MapUpdate::from(MapState::default()))
            .unwrap();
        for edit in [
            MapUpdate {
                upsert: Some(vec![obstacle(name)]),
                ..MapUpdate::default()
            },
            MapUpdate {
                remove: Some(vec![name.to_string()]),
                ..MapUpdate::default()
            },
        ] {
            let e = store.apply("m", edit).unwrap_err();
            assert_eq!(e.code.as_str(), "bad_request", "{name:?}: {e}");
        }
        drop(store);

        for (k, update) in [named, shaped].into_iter().enumerate() {
            let state = MapState {
                map: format!("f{k}"),
                version: 1,
                obstacles: update.obstacles.unwrap(),
                shapes: update.shapes.unwrap_or_default(),
                ..MapState::default()
            };
            let file = dir.path().join(format!("f{k}.json"));
            fs::write(file, serde_json::to_vec(&state).unwrap()).unwrap();
        }
        let store = MapStore::open(dir.path()).unwrap();
        assert!(
            store.get("f0").is_none() && store.get("f1").is_none(),
            "{name:?}"
        );
        assert_eq!(store.quarantined().len(), 2, "{name:?}");
        for q in store.quarantined() {
            assert!(q.reason.contains("bad_request"), "{name:?}: {}", q.reason);
        }
    }
}

/// Start-ups that each leave temporary files behind never grow the quarantine past its
/// bound: the newest files are kept.
#[test]
fn the_quarantine_is_bounded_across_start_ups() {
    use polycbf_server::store::QUARANTINE_MAX_FILES;
    let dir = tempfile::tempdir().unwrap();
    let store = MapStore::open(dir.path()).unwrap();
    write(&store, "a", "w1");
    drop(store);
    for round in 0..3 {
        for k in 0..QUARANTINE_MAX_FILES / 2 + 1 {
            fs::write(dir.path().join(format!(".a.json.{round}{k}.tmp")), "torn").unwrap();
        }
        let store = MapStore::open(dir.path()).unwrap();
        assert_eq!(tag(&store, "a"), "w1");
        assert_eq!(store.quarantined().len(), QUARANTINE_MAX_FILES / 2 + 1);
        let held = quarantine(dir.path()).len();
        assert!(held <= QUARANTINE_MAX_FILES, "round {round}: {held} files");
    }
    assert_eq!(quarantine(dir.path()).len(), QUARANTINE_MAX_FILES);
}
