//! The table's behaviour across its files: search, prediction, expiry, tags.

use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Vector2;
use polycbf_core::model::Model;
use polycbf_core::{ConvexPolygon, Pose};

use super::predict::{predict_agent, predict_robot, Reading};
use super::*;

fn square() -> Arc<ConvexPolygon> {
    Arc::new(ConvexPolygon::rectangle(0.5, 0.5).unwrap())
}

fn robot(x: f64, y: f64, vx: f64, at: Instant) -> RobotEntry {
    RobotEntry {
        shape: square(),
        model: Model::SingleIntegrator,
        state: vec![x, y],
        u: vec![vx, 0.0],
        rate: 1.0,
        at,
        ttl: Duration::from_millis(500),
        priority: None,
        held_since: None,
        remote: false,
    }
}

#[test]
fn neighbours_are_found_predicted_and_expire() {
    let fleet = MapFleet::default();
    let t0 = Instant::now();
    fleet.put_robot("a", robot(0.0, 0.0, 1.0, t0), NO_TAG);
    fleet.put_robot("far", robot(40.0, 0.0, 0.0, t0), NO_TAG);
    let now = t0 + Duration::from_millis(100);
    let near = fleet.near(&Vector2::new(1.0, 0.0), |_| 1.0, now, |id, _| id == "me");
    assert_eq!(near.len(), 1);
    let a = &near[0];
    assert_eq!(&*a.id, "a");
    // Predicted 0.1 s at 1 m/s, to rounding; margin 2 · 1 m/s · 0.1 s.
    assert!((a.pose.x - 0.1).abs() < 1e-12, "{}", a.pose.x);
    assert!((a.margin - 0.2).abs() < 1e-12);
    assert!(fleet
        .near(&Vector2::new(1.0, 0.0), |_| 1.0, now, |id, _| id == "a")
        .is_empty());
    assert_eq!(fleet.table("m", now).robots.len(), 2);
    // Past the TTL it is gone, from the table too.
    let later = t0 + Duration::from_millis(600);
    assert!(fleet
        .near(&Vector2::new(1.0, 0.0), |_| 1.0, later, |_, _| false)
        .is_empty());
    assert!(fleet.table("m", later).robots.is_empty());
}

#[test]
fn a_robot_that_moves_changes_cells() {
    let fleet = MapFleet::default();
    let t0 = Instant::now();
    fleet.put_robot("a", robot(0.0, 0.0, 0.0, t0), NO_TAG);
    fleet.put_robot("a", robot(30.0, 0.0, 0.0, t0), NO_TAG);
    assert!(fleet
        .near(&Vector2::zeros(), |_| 1.0, t0, |_, _| false)
        .is_empty());
    assert_eq!(
        fleet
            .near(&Vector2::new(30.0, 0.0), |_| 1.0, t0, |_, _| false)
            .len(),
        1
    );
    let members: usize = fleet.cells.iter().map(|c| c.len()).sum();
    assert_eq!(
        (members, fleet.cells.len()),
        (1, 1),
        "the cell left is dropped"
    );
}

#[test]
fn agents_move_at_their_velocity() {
    let fleet = MapFleet::default();
    let t0 = Instant::now();
    fleet.put_agent(
        "p",
        AgentEntry {
            shape: square(),
            pose: Pose::new(0.0, 0.0, 0.0),
            velocity: Vector2::new(0.0, 1.0),
            max_speed: 1.5,
            at: t0,
            ttl: Duration::from_secs(1),
        },
    );
    let n = fleet.near(
        &Vector2::new(0.0, 0.5),
        |_| 0.5,
        t0 + Duration::from_millis(200),
        |_, _| true,
    );
    assert_eq!(n.len(), 1, "agents are not skipped as robots are");
    assert!((n[0].pose.y - 0.2).abs() < 1e-12);
    assert!((n[0].margin - 0.5).abs() < 1e-12);
}

/// The cheap test on stored poses leaves out only entries the exact test on predicted
/// poses would: over random robots (some turning, a shape off its origin) and agents
/// of random ages, `near` finds exactly the entries that predicting every one finds.
#[test]
fn entries_left_unpredicted_are_all_out_of_reach() {
    use rand::{rngs::StdRng, Rng, SeedableRng};
    let mut rng = StdRng::seed_from_u64(11);
    // A triangle whose bounding circle is centred far from its origin.
    let off = Arc::new(
        ConvexPolygon::new(&[[0.0, 0.9], [-0.87, -0.5], [0.87, -0.5]].map(|[x, y]| [x, y - 0.85]))
            .unwrap(),
    );
    for round in 0..300 {
        let fleet = MapFleet::default();
        let t0 = Instant::now();
        let now = t0 + Duration::from_millis(400);
        let mut entries = Vec::new();
        for k in 0..60 {
            let at = t0 + Duration::from_millis(rng.gen_range(0..400));
            let (x, y) = (rng.gen_range(-6.0..6.0), rng.gen_range(-6.0..6.0));
            let shape = if k % 2 == 0 { off.clone() } else { square() };
            if k % 3 == 0 {
                let e = AgentEntry {
                    shape,
                    pose: Pose::new(x, y, rng.gen_range(-3.0..3.0)),
                    velocity: Vector2::new(rng.gen_range(-1.5..1.5), rng.gen_range(-1.5..1.5)),
                    max_speed: rng.gen_range(0.0..2.0),
                    at,
                    ttl: Duration::from_secs(1),
                };
                fleet.put_agent(&format!("a{k}"), e.clone());
                entries.push(predict_agent(&Arc::from(format!("a{k}")), &e, now));
            } else {
                let e = RobotEntry {
                    shape,
                    model: Model::KinematicUnicycle,
                    state: vec![x, y, rng.gen_range(-3.0..3.0)],
                    u: vec![rng.gen_range(-1.0..1.0), rng.gen_range(-2.0..2.0)],
                    rate: 1.0 + 2.0 * 1.3,
                    at,
                    ttl: Duration::from_secs(1),
                    priority: None,
                    held_since: None,
                    remote: false,
                };
                fleet.put_robot(&format!("r{k}"), e.clone(), NO_TAG);
                entries.push(predict_robot(&Arc::from(format!("r{k}")), &e, now));
            }
        }
        let centre = Vector2::new(rng.gen_range(-2.0..2.0), rng.gen_range(-2.0..2.0));
        let radius = |speed: f64| 0.5 + 0.2 * speed;
        let mut want: Vec<String> = entries
            .into_iter()
            .filter_map(|r| match r {
                Reading::Live(n) => Some(n),
                Reading::Expired | Reading::OutOfReach => None,
            })
            .filter(|n| {
                let (c, r) = n.pose.bounding_circle_of(&n.shape);
                (c - centre).norm() - r - n.margin <= radius(n.speed)
            })
            .map(|n| n.id.to_string())
            .collect();
        let mut got: Vec<String> = fleet
            .near(&centre, radius, now, |_, _| false)
            .into_iter()
            .map(|n| n.id.to_string())
            .collect();
        want.sort();
        got.sort();
        assert!(
            !want.is_empty() || round > 0,
            "the test reaches some entries"
        );
        assert_eq!(got, want, "round {round}");
    }
}

/// A batch's tag is its names in order; entries keep the tag of their latest put, so
/// a robot stored by a request of its own after a batch is no longer skipped as the
/// batch's.
#[test]
fn entries_carry_the_tag_of_their_latest_put() {
    let fleet = Fleet::default();
    let tag = fleet.batch_tag(["a", "b"].into_iter());
    assert_eq!(tag, fleet.batch_tag(["a", "b"].into_iter()));
    assert_ne!(tag, fleet.batch_tag(["b", "a"].into_iter()));
    assert_ne!(tag, fleet.batch_tag(["ab"].into_iter()));
    assert_ne!(tag, NO_TAG);
    let table = MapFleet::default();
    let t0 = Instant::now();
    table.put_robot("a", robot(0.0, 0.0, 0.0, t0), tag);
    table.put_robot("c", robot(0.5, 0.0, 0.0, t0), NO_TAG);
    let seen = |table: &MapFleet| {
        let mut ids: Vec<String> = table
            .near(&Vector2::zeros(), |_| 2.0, t0, |_, t| t == tag)
            .iter()
            .map(|n| n.id.to_string())
            .collect();
        ids.sort();
        ids
    };
    assert_eq!(seen(&table), ["c"]);
    table.put_robot("a", robot(0.1, 0.0, 0.0, t0), NO_TAG);
    assert_eq!(
        seen(&table),
        ["a", "c"],
        "re-put in the same cell, untagged"
    );
    table.put_robot("a", robot(0.1, 0.0, 0.0, t0), tag);
    assert_eq!(seen(&table), ["c"]);
}

fn agent(x: f64, max_speed: f64, at: Instant, ttl: Duration) -> AgentEntry {
    AgentEntry {
        shape: square(),
        pose: Pose::new(x, 0.0, 0.0),
        velocity: Vector2::zeros(),
        max_speed,
        at,
        ttl,
    }
}

/// One fast agent widens every search only while it counts: once it is replaced by a
/// slow sample, or expires and is swept, the search's terms fall back to the slow
/// entries', and the sweep frees every expired entry and its cell.
#[test]
fn the_search_widens_only_while_a_wide_entry_counts() {
    let fleet = MapFleet::default();
    let t0 = Instant::now();
    for k in 0..1000 {
        let e = agent(200.0 + k as f64, 1.0, t0, Duration::from_secs(10));
        fleet.put_agent(&format!("far{k}"), e);
    }
    let baseline = (fleet.reach(), fleet.max_speed());
    // (0.25·√2 bounding radius + 1 m/s · 10 s), rounded up to a sixteenth.
    assert!((baseline.0 - 10.375).abs() < 1e-12, "{baseline:?}");
    assert_eq!(baseline.1, 1.0);
    fleet.put_agent("fast", agent(0.0, 1000.0, t0, Duration::from_secs(5)));
    assert!(fleet.reach() > 5000.0 && fleet.max_speed() == 1000.0);
    // The search from the origin now spans the far agents (it finds none of them).
    assert!(fleet.reach() + 1.0 > 1200.0);
    assert_eq!(
        fleet
            .near(&Vector2::zeros(), |_| 1.0, t0, |_, _| false)
            .len(),
        1
    );
    // Replaced by a slow sample: back at once.
    fleet.put_agent("fast", agent(0.0, 1.0, t0, Duration::from_secs(5)));
    assert_eq!((fleet.reach(), fleet.max_speed()), baseline);
    assert_eq!(
        fleet
            .near(&Vector2::zeros(), |_| 1.0, t0, |_, _| false)
            .len(),
        1
    );
    // Fast again, then past its TTL: the sweep frees it, no search needed.
    let t1 = t0 + Duration::from_secs(1);
    fleet.put_agent("fast", agent(0.0, 1000.0, t1, Duration::from_secs(5)));
    fleet.put_robot("r", robot(0.0, 0.0, 0.0, t1), NO_TAG);
    fleet.sweep(t1 + Duration::from_secs(6));
    assert_eq!((fleet.reach(), fleet.max_speed()), baseline);
    assert!(fleet.agents.get("fast").is_none() && fleet.robots.get("r").is_none());
    // And once everything has expired, nothing is left: entries, cells, extents.
    fleet.sweep(t0 + Duration::from_secs(11));
    assert!(fleet.agents.is_empty() && fleet.robots.is_empty() && fleet.cells.is_empty());
    assert_eq!((fleet.reach(), fleet.max_speed()), (0.0, 0.0));
}

/// A state farther from the robot's live entry than its bounds allow is refused, the
/// entry left where it was and the id reported; a near one is taken, and so is any once
/// the entry has expired.
#[test]
fn a_state_its_entry_rules_out_is_refused() {
    use polycbf_proto::limits::PLAUSIBILITY_MARGIN_M;
    use polycbf_proto::ErrorCode;
    let fleet = Fleet::default();
    let table = fleet.map("m");
    let t0 = Instant::now();
    table.put_robot("y", robot(0.0, 0.0, 0.0, t0), NO_TAG);
    let t = t0 + Duration::from_millis(100);
    // Rate 1 m/s over 0.1 s, plus the margin.
    let edge = 0.1 + PLAUSIBILITY_MARGIN_M;
    // Plausible, it is the time since its entry.
    let interval = table.check_plausible("y", Vector2::new(edge - 1e-9, 0.0), t);
    assert!((interval.unwrap() - 0.1).abs() < 1e-12);
    let e = table
        .check_plausible("y", Vector2::new(edge + 1e-3, 0.0), t)
        .unwrap_err();
    assert_eq!(e.code, ErrorCode::ImplausibleState, "{e}");
    let e = table
        .check_plausible("y", Vector2::new(50.0, 0.0), t)
        .unwrap_err();
    assert!(e.message.contains("\"y\""), "{e}");
    assert_eq!(table.robots.get("y").unwrap().0.state, vec![0.0, 0.0]);
    assert_eq!(
        fleet
            .implausible_states
            .load(std::sync::atomic::Ordering::Relaxed),
        2
    );
    assert!(table.is_contested("y", t));
    let listed = fleet.contested(t);
    assert_eq!(listed.len(), 1);
    assert_eq!(
        (listed[0].map.as_str(), listed[0].robot.as_str()),
        ("m", "y")
    );
    assert_eq!((listed[0].refused, listed[0].flips), (2, 0));
    assert!(table.table("m", t).robots[0].contested);
    // Other ids are untouched; past the TTL anything goes; past the window it is clear.
    assert_eq!(
        table.check_plausible("z", Vector2::new(50.0, 0.0), t),
        Ok(0.0)
    );
    let late = t0 + Duration::from_millis(600);
    assert!(table
        .check_plausible("y", Vector2::new(50.0, 0.0), late)
        .is_ok());
    let clear = t + Duration::from_secs_f64(polycbf_proto::limits::CONTESTED_WINDOW_S + 0.1);
    assert!(!table.is_contested("y", clear));
    table.sweep(clear);
    assert!(table.contests.is_empty());
}

/// Two senders a little apart on one id, both plausible, make its entry jump back and
/// forth: reported after two flips. A robot that drives, stops and backs up within its
/// bounds is not.
#[test]
fn an_entry_that_flips_between_two_places_is_contested() {
    let table = MapFleet::default();
    let t0 = Instant::now();
    let at = |ms: u64| t0 + Duration::from_millis(ms);
    for (k, x) in [0.0, 0.4, 0.0, 0.4].into_iter().enumerate() {
        table.put_robot("y", robot(x, 0.0, 0.0, at(10 * k as u64)), NO_TAG);
    }
    assert!(table.is_contested("y", at(40)));
    // 1 m/s for 10 ms a step: forward, forward, back, back.
    for (k, x) in [0.0, 0.01, 0.02, 0.01, 0.0].into_iter().enumerate() {
        table.put_robot("w", robot(x, 0.0, 0.0, at(10 * k as u64)), NO_TAG);
    }
    assert!(!table.is_contested("w", at(50)));
}

/// `status` lists at most [`MAX_CONTESTED_LISTED`] contested robots, the most refused
/// first, however many ids a sender invents.
#[test]
fn the_contested_list_is_bounded() {
    let fleet = Fleet::default();
    let table = fleet.map("m");
    let t0 = Instant::now();
    for k in 0..200 {
        table.refuse(&format!("fake{k:03}"), t0, String::new());
    }
    for _ in 0..3 {
        table.refuse("noisy", t0, String::new());
    }
    let listed = fleet.contested(t0);
    assert_eq!(listed.len(), MAX_CONTESTED_LISTED);
    assert_eq!((listed[0].robot.as_str(), listed[0].refused), ("noisy", 3));
    assert_eq!(listed[1].robot, "fake000");
}

/// A robot held in entry after entry is held since the first of them; a free entry ends
/// the run, and so does an entry that had expired before the next came.
#[test]
fn a_hold_runs_from_its_first_entry_until_a_free_one_or_a_gap() {
    let fleet = MapFleet::default();
    let t0 = Instant::now();
    let at = |ms: u64| t0 + Duration::from_millis(ms);
    let held = |ms: u64| RobotEntry {
        held_since: Some(at(ms)),
        remote: false,
        ..robot(0.0, 0.0, 0.0, at(ms))
    };
    let blocked = |ms: u64| {
        let table = fleet.table("m", at(ms));
        (table.robots[0].blocked_s, fleet.blocked(at(ms)))
    };
    fleet.put_robot("r", held(0), NO_TAG);
    fleet.put_robot("r", held(200), NO_TAG);
    let (s, (count, longest)) = blocked(250);
    assert!((s - 0.2).abs() < 1e-9 && count == 1 && (longest - 0.2).abs() < 1e-9);
    fleet.put_robot("r", robot(0.0, 0.0, 0.0, at(300)), NO_TAG);
    assert_eq!(blocked(300), (0.0, (0, 0.0)));
    fleet.put_robot("r", held(400), NO_TAG);
    fleet.put_robot("r", held(1_000), NO_TAG); // 600 ms after an entry that counts 500 ms
    assert_eq!(blocked(1_000), (0.0, (1, 0.0)));
    fleet.put_robot("r", held(1_100), NO_TAG);
    let (s, _) = blocked(1_100);
    assert!((s - 0.1).abs() < 1e-9, "{s}");
    // An expired entry is not counted.
    assert_eq!(fleet.blocked(at(2_000)), (0, 0.0));
}

/// What a replica publishes is chosen by the order entries were stored, not by their
/// times: an entry stamped before the last flush but stored after it is still published
/// once; another replica's entries never are; a later entry of a robot that is older
/// than the one held does not replace it.
#[test]
fn entries_are_published_in_the_order_they_were_stored() {
    let fleet = MapFleet::default();
    let t0 = Instant::now();
    fleet.put_robot("a", robot(0.0, 0.0, 0.0, t0), NO_TAG);
    let first = fleet.stored();
    assert_eq!(first, 1);
    // Stamped at t0 (when its request arrived), stored after the flush that read `first`.
    fleet.put_robot("b", robot(2.0, 0.0, 0.0, t0), NO_TAG);
    let remote = RobotEntry {
        remote: true,
        ..robot(4.0, 0.0, 0.0, t0 + Duration::from_millis(1))
    };
    assert!(fleet.put_remote("c", remote.clone()));
    assert!(!fleet.put_remote("c", RobotEntry { at: t0, ..remote }));
    let upto = fleet.stored();
    let now = t0 + Duration::from_millis(2);
    let ids = |got: Vec<(Arc<str>, RobotEntry)>| {
        let mut ids: Vec<String> = got.into_iter().map(|(id, _)| id.to_string()).collect();
        ids.sort();
        ids
    };
    assert_eq!(ids(fleet.made_between((0, first), now)), ["a"]);
    assert_eq!(ids(fleet.made_between((first, upto), now)), ["b"]);
    assert!(fleet.made_between((upto, upto), now).is_empty());
}
