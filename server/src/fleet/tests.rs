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
