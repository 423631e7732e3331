//! The load generator's report: a table for people, JSON for scripts.

use std::fmt::Write as _;
use std::sync::atomic::Ordering;
use std::time::Duration;

use hdrhistogram::Histogram;
use polycbf_proto::FilterOutcome;
use serde::Serialize;

use super::config::{LoadConfig, RightOfWay, Target};
use super::contacts::ROBOT_PREDICTION;
use super::gaps::{self, GAP_LIMIT};
use super::live::Live;
use super::robot::Robot;
use super::timeline::Timeline;
use super::world::{World, COLLISION_TOLERANCE};

/// Latency percentiles, ms.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Latency {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

impl Latency {
    /// The percentiles of a histogram of µs.
    fn of(h: &Histogram<u64>) -> Self {
        let ms = |q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        Self {
            p50: ms(0.5),
            p90: ms(0.9),
            p99: ms(0.99),
            p999: ms(0.999),
            max: h.max() as f64 / 1000.0,
        }
    }
}

/// Query counts.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Queries {
    /// Sent.
    pub sent: u64,
    /// Answered in time.
    pub ok: u64,
    /// Answered with an error (for a batch: robots whose result was an error).
    pub error: u64,
    /// Not answered by the deadline.
    pub timeout: u64,
}

/// Filter statuses among the replies.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Statuses {
    /// Every constraint held.
    pub optimal: u64,
    /// Constraints relaxed.
    pub relaxed: u64,
    /// No control found; the robot braked.
    pub infeasible: u64,
}

/// What one load run measured.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// `service` or `echo`.
    pub target: &'static str,
    /// `per_robot` or `batch`.
    pub mode: &'static str,
    /// The map driven in, which the load generator's own check holds the robots to.
    pub map: String,
    /// Its version.
    pub map_version: u64,
    /// The map the requests named: `map` itself, or for a circles run its disc-cut copy
    /// `{map}-discs` (see [`super::discs`]).
    pub service_map: String,
    /// The robots' model.
    pub model: &'static str,
    /// How many robots.
    pub robots: usize,
    /// Robots per Zenoh session, in `--side` order (robot k on side k % sides); one entry
    /// for a run on one session.
    pub sides: Vec<usize>,
    /// Whether the service was asked to keep the robots off each other and the agents.
    pub peers: bool,
    /// Who gave the right of way: `service`, `own` or `none`.
    pub right_of_way: &'static str,
    /// The shapes the service computed the barriers on: `polygons` or `circles` (the
    /// independent check always uses the polygons).
    pub geometry: &'static str,
    /// How many agents walked through the map.
    pub agents: usize,
    /// Agent samples put to the service (each agent's once a tick on every side).
    pub agent_samples: u64,
    /// Loop rate, Hz (0: back to back).
    pub rate_hz: f64,
    /// The reply deadline, ms.
    pub deadline_ms: f64,
    /// Wall time of the run, s.
    pub seconds: f64,
    /// Queries.
    pub queries: Queries,
    /// Replies in time per second.
    pub queries_per_s: f64,
    /// Robot ticks per second (equal to `queries_per_s` per robot; robots × that batched).
    pub robot_ticks_per_s: f64,
    /// Latency of the replies in time.
    pub latency_ms: Latency,
    /// The load generator's own work a tick, ms: building and encoding the requests,
    /// decoding the replies, integrating, the independent check (for a batch, the whole
    /// fleet's tick; per robot, one robot's).
    pub own_work_ms: Latency,
    /// Robot ticks without a control by the deadline: the robot braked.
    pub deadline_misses: u64,
    /// Robot ticks skipped because the load generator's own loop fell behind its rate.
    pub ticks_skipped: u64,
    /// The longest any robot went between two answered replies, ms: from the send time of
    /// its last answered request to the arrival of its next answered reply, or to the
    /// run's end when none came ([`super::gaps`]).
    pub worst_gap_ms: f64,
    /// The 99th percentile over robots of each robot's worst gap, ms.
    pub gap_p99_ms: f64,
    /// Robots whose worst gap was longer than [`GAP_LIMIT`] (100 ms).
    pub robots_gap_over_100ms: usize,
    /// Goals reached.
    pub goals_reached: u64,
    /// Goals given up after no progress for 5 s (the filter is not a planner).
    pub goals_abandoned: u64,
    /// Smallest h in any reply (`null` for the echo).
    pub min_h: Option<f64>,
    /// Smallest robot-to-obstacle signed distance by the load generator's own check, m
    /// (capped at 1 m).
    pub min_clearance: f64,
    /// Smallest robot-to-robot signed distance by that check, m (capped at 0.25 m).
    pub min_robot_clearance: f64,
    /// Robot ticks in contact with anything by that check (sd < −1e-6).
    pub collisions: u64,
    /// Robot ticks in contact with an obstacle.
    pub obstacle_collisions: u64,
    /// Robot ticks in contact with another robot.
    pub robot_collisions: u64,
    /// Robot ticks in contact with an agent, `agent_caused` included.
    pub agent_collisions: u64,
    /// Robot ticks in contact with an agent while the robot was at rest: the agent walked
    /// into it.
    pub agent_caused: u64,
    /// Robot ticks in contact with an agent while the robot moved away from it: its point
    /// of the deepest contact moved along the contact normal, towards the agent, at most
    /// 1 mm/s.
    pub agent_moving_away: u64,
    /// Robot ticks in contact with an agent while the robot moved towards it: the robot
    /// drove into a person.
    pub agent_moving_towards: u64,
    /// Robot-seconds the replies said robots were held (`blocked_by` not empty).
    pub blocked_robot_s: f64,
    /// Robots that collided at least once.
    pub robots_in_collision: usize,
    /// Robots that moved more than 0.1 m.
    pub robots_moved: usize,
    /// Shortest path of any robot, m.
    pub min_travelled: f64,
    /// Filter statuses.
    pub statuses: Statuses,
    /// Mean request size, bytes.
    pub request_bytes: f64,
    /// Mean reply size, bytes.
    pub reply_bytes: f64,
    /// Mean reply bytes a robot tick: a reply's payload, a batch's over its robots (the
    /// service's replies are the lean form, the least barrier without the list).
    pub reply_bytes_per_robot: f64,
    /// Replies and misses per second.
    pub timeline: Timeline,
    /// The first error reply, to say what went wrong.
    pub first_error: Option<String>,
}

impl Report {
    pub(super) fn new(
        config: &LoadConfig,
        target: Target,
        world: &World,
        robots: &[Robot],
        live: &Live,
        seconds: f64,
        sides: Vec<usize>,
    ) -> Self {
        let get = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
        let ok = get(&live.ok);
        let h = live.latency_us.lock().expect("live lock").clone();
        let own = live.own_work_us.lock().expect("live lock").clone();
        let per_query = if config.batch {
            robots.len() as f64
        } else {
            1.0
        };
        let min_h = live.min_h();
        let worst_gaps: Vec<Duration> = robots.iter().map(|r| r.gaps.worst()).collect();
        let ms = |d: Duration| d.as_secs_f64() * 1000.0;
        Self {
            target: match target {
                Target::Service => "service",
                Target::Echo => "echo",
            },
            mode: if config.batch { "batch" } else { "per_robot" },
            map: world.map.clone(),
            map_version: world.version,
            service_map: config.map.clone(),
            model: config.model.name(),
            robots: robots.len(),
            sides,
            peers: config.peers,
            right_of_way: match config.right_of_way {
                RightOfWay::Service => "service",
                RightOfWay::Own => "own",
                RightOfWay::None => "none",
            },
            geometry: config.geometry.as_str(),
            agents: config.agents,
            agent_samples: get(&live.agent_samples),
            rate_hz: config.rate_hz,
            deadline_ms: config.tick_deadline().as_secs_f64() * 1000.0,
            seconds,
            queries: Queries {
                sent: get(&live.sent),
                ok,
                error: get(&live.errors),
                timeout: get(&live.timeouts),
            },
            queries_per_s: ok as f64 / seconds,
            robot_ticks_per_s: ok as f64 * per_query / seconds,
            latency_ms: Latency::of(&h),
            own_work_ms: Latency::of(&own),
            deadline_misses: get(&live.deadline_misses),
            ticks_skipped: get(&live.skipped),
            worst_gap_ms: ms(worst_gaps.iter().copied().max().unwrap_or_default()),
            robots_gap_over_100ms: worst_gaps.iter().filter(|&&g| g > GAP_LIMIT).count(),
            gap_p99_ms: ms(gaps::quantile(worst_gaps, 0.99)),
            goals_reached: robots.iter().map(|r| r.goals_reached).sum(),
            goals_abandoned: robots.iter().map(|r| r.goals_abandoned).sum(),
            min_h: (target == Target::Service && min_h.is_finite()).then_some(min_h),
            // The echo's robots are checked too, so that both runs load the client alike;
            // they drive u_nom unfiltered, so theirs are the collisions the filter prevents.
            min_clearance: robots
                .iter()
                .map(|r| r.min_clearance)
                .fold(f64::INFINITY, f64::min),
            min_robot_clearance: robots
                .iter()
                .map(|r| r.min_robot_clearance)
                .fold(ROBOT_PREDICTION, f64::min),
            collisions: robots.iter().map(|r| r.collisions).sum(),
            obstacle_collisions: robots.iter().map(|r| r.obstacle_collisions).sum(),
            robot_collisions: robots.iter().map(|r| r.robot_collisions).sum(),
            agent_collisions: robots.iter().map(|r| r.agent_collisions).sum(),
            agent_caused: robots.iter().map(|r| r.agent_caused).sum(),
            agent_moving_away: robots.iter().map(|r| r.agent_moving_away).sum(),
            agent_moving_towards: robots.iter().map(|r| r.agent_moving_towards).sum(),
            blocked_robot_s: robots.iter().map(|r| r.blocked_s).sum(),
            robots_in_collision: robots.iter().filter(|r| r.collisions > 0).count(),
            robots_moved: robots.iter().filter(|r| r.travelled > 0.1).count(),
            min_travelled: robots
                .iter()
                .map(|r| r.travelled)
                .fold(f64::INFINITY, f64::min),
            statuses: Statuses {
                optimal: live.status_count(FilterOutcome::Optimal),
                relaxed: live.status_count(FilterOutcome::Relaxed),
                infeasible: live.status_count(FilterOutcome::Infeasible),
            },
            request_bytes: get(&live.request_bytes) as f64 / ok.max(1) as f64,
            reply_bytes: get(&live.reply_bytes) as f64 / ok.max(1) as f64,
            reply_bytes_per_robot: get(&live.reply_bytes) as f64
                / (ok.max(1) as f64 * per_query.max(1.0)),
            timeline: live.timeline.lock().expect("live lock").clone(),
            first_error: live.first_error.lock().expect("live lock").clone(),
        }
    }

    /// Whether the independent check found a collision the service should have
    /// prevented: with an obstacle; with another robot or, with the robot moving towards
    /// it, an agent, when the service was asked to keep the robots off them (`peers`).
    /// An agent may walk into a robot at rest or moving away: the robot cannot outrun it.
    pub fn collided(&self) -> bool {
        let obstacles = self.obstacle_collisions > 0 || self.min_clearance < -COLLISION_TOLERANCE;
        let others = self.robot_collisions > 0
            || self.min_robot_clearance < -COLLISION_TOLERANCE
            || self.agent_moving_towards > 0;
        obstacles || (self.peers && others)
    }
}

/// A run against the service, and optionally a baseline with the same load: the echo,
/// the service with peers off, or the service on circles.
#[derive(Debug, Clone, Serialize)]
pub struct LoadReport {
    /// Against the service.
    pub service: Report,
    /// Against the echo.
    pub echo: Option<Report>,
    /// Service queries/s over echo queries/s.
    pub ratio: Option<f64>,
    /// Against the service with peers off: the robots drive through each other.
    pub peers_off: Option<Report>,
    /// Goals reached over those of the peers-off run.
    pub goals_ratio: Option<f64>,
    /// Against the service with `geometry: circles`: every body as its bounding circle.
    pub circles: Option<Report>,
    /// Goals reached over those of the circles run (`null` without one, or when it
    /// reached none).
    pub exact_over_circles: Option<f64>,
}

impl LoadReport {
    /// The run against the service and the baselines run, with their ratios.
    pub fn new(
        service: Report,
        echo: Option<Report>,
        peers_off: Option<Report>,
        circles: Option<Report>,
    ) -> Self {
        let ratio = (echo.as_ref()).map(|e| service.queries_per_s / e.queries_per_s.max(1e-9));
        let goals_ratio = (peers_off.as_ref())
            .map(|off| service.goals_reached as f64 / off.goals_reached.max(1) as f64);
        let exact_over_circles = (circles.as_ref())
            .filter(|c| c.goals_reached > 0)
            .map(|c| service.goals_reached as f64 / c.goals_reached as f64);
        Self {
            service,
            echo,
            ratio,
            peers_off,
            goals_ratio,
            circles,
            exact_over_circles,
        }
    }

    /// The report as a table.
    pub fn table(&self) -> String {
        let reports: Vec<&Report> = (std::iter::once(&self.service).chain(&self.echo))
            .chain(&self.peers_off)
            .chain(&self.circles)
            .collect();
        let mut rows: Vec<(&str, Vec<String>)> = Vec::new();
        let mut row = |name: &'static str, f: &dyn Fn(&Report) -> String| {
            rows.push((name, reports.iter().map(|r| f(r)).collect()));
        };
        let n = |v: u64| group(v);
        row("robots", &|r| format!("{} × {} Hz", r.robots, r.rate_hz));
        row("mode", &|r| r.mode.to_string());
        row("sides (robots each)", &|r| {
            (r.sides.iter().map(|n| n.to_string()))
                .collect::<Vec<_>>()
                .join(" / ")
        });
        row("queries sent", &|r| n(r.queries.sent));
        row("  ok / error / timeout", &|r| {
            format!(
                "{} / {} / {}",
                n(r.queries.ok),
                n(r.queries.error),
                n(r.queries.timeout)
            )
        });
        row("queries/s", &|r| format!("{:.0}", r.queries_per_s));
        row("robot ticks/s", &|r| format!("{:.0}", r.robot_ticks_per_s));
        row("latency p50 / p90 ms", &|r| {
            format!("{:.2} / {:.2}", r.latency_ms.p50, r.latency_ms.p90)
        });
        row("latency p99 / p99.9 ms", &|r| {
            format!("{:.2} / {:.2}", r.latency_ms.p99, r.latency_ms.p999)
        });
        row("latency max ms", &|r| format!("{:.1}", r.latency_ms.max));
        row("own work a tick p50 / p99 ms", &|r| {
            format!("{:.2} / {:.2}", r.own_work_ms.p50, r.own_work_ms.p99)
        });
        row("deadline misses", &|r| {
            format!(
                "{} (deadline {:.0} ms)",
                n(r.deadline_misses),
                r.deadline_ms
            )
        });
        row("ticks skipped (loop behind)", &|r| n(r.ticks_skipped));
        row("reply gap worst / p99 of robots ms", &|r| {
            format!("{:.1} / {:.1}", r.worst_gap_ms, r.gap_p99_ms)
        });
        row("robots with a gap over 100 ms", &|r| {
            format!("{} of {}", r.robots_gap_over_100ms, r.robots)
        });
        row("goals reached / given up", &|r| {
            format!("{} / {}", n(r.goals_reached), n(r.goals_abandoned))
        });
        row("blocked robot-seconds", &|r| {
            format!("{:.1}", r.blocked_robot_s)
        });
        row("right of way", &|r| r.right_of_way.to_string());
        row("geometry", &|r| r.geometry.to_string());
        row("service map", &|r| r.service_map.clone());
        row("min h (replies)", &|r| {
            r.min_h.map_or("-".into(), |h| format!("{h:.4} m"))
        });
        row("peers / agents", &|r| {
            format!("{} / {}", if r.peers { "on" } else { "off" }, r.agents)
        });
        row("min clearance (own check)", &|r| {
            format!("{:.4} m", r.min_clearance)
        });
        row("min robot clearance (own check)", &|r| {
            format!("{:.4} m", r.min_robot_clearance)
        });
        row("collisions (own check)", &|r| {
            format!(
                "{} ticks, {} robots",
                n(r.collisions),
                r.robots_in_collision
            )
        });
        row("  obstacle / robot ticks", &|r| {
            format!("{} / {}", n(r.obstacle_collisions), n(r.robot_collisions))
        });
        row("  agent ticks", &|r| n(r.agent_collisions));
        row("    robot at rest / away / towards", &|r| {
            format!(
                "{} / {} / {}",
                n(r.agent_caused),
                n(r.agent_moving_away),
                n(r.agent_moving_towards)
            )
        });
        row("relaxed / infeasible", &|r| {
            format!("{} / {}", n(r.statuses.relaxed), n(r.statuses.infeasible))
        });
        row("robots moved", &|r| {
            format!("{} of {}", r.robots_moved, r.robots)
        });
        row("request / reply bytes", &|r| {
            format!("{:.0} / {:.0}", r.request_bytes, r.reply_bytes)
        });
        row("reply bytes per robot", &|r| {
            format!("{:.0}", r.reply_bytes_per_robot)
        });
        let width = rows
            .iter()
            .map(|(k, _)| k.chars().count())
            .max()
            .unwrap_or(0);
        let col = rows
            .iter()
            .flat_map(|(_, v)| v.iter().map(|s| s.chars().count()))
            .max()
            .unwrap_or(0)
            .max(7);
        let mut out = String::new();
        let _ = write!(out, "{:width$}", "");
        for r in &reports {
            let label = match (r.target, r.peers, r.geometry) {
                ("service", false, _) => "peers off",
                ("service", true, "circles") => "circles",
                (target, _, _) => target,
            };
            let _ = write!(out, "  {label:>col$}");
        }
        out.push('\n');
        for (name, values) in rows {
            let _ = write!(out, "{name:width$}");
            for v in values {
                let _ = write!(out, "  {v:>col$}");
            }
            out.push('\n');
        }
        if let Some(ratio) = self.ratio {
            let _ = writeln!(out, "service / echo queries/s: {ratio:.2}");
            let _ = writeln!(
                out,
                "(the echo's robots drive u_nom unfiltered: its collisions are what the filter prevents)"
            );
        }
        if let Some(ratio) = self.goals_ratio {
            let _ = writeln!(out, "goals reached over the peers-off run's: {ratio:.2}");
        }
        match (&self.circles, self.exact_over_circles) {
            (Some(_), Some(ratio)) => {
                let _ = writeln!(out, "goals reached over the circles run's: {ratio:.2}");
            }
            (Some(_), None) => {
                let _ = writeln!(out, "circles reached no goal");
            }
            (None, _) => {}
        }
        if let Some(e) = &self.service.first_error {
            let _ = writeln!(out, "first error: {e}");
        }
        out
    }
}

/// `1234567` as `1,234,567`.
fn group(v: u64) -> String {
    let s = v.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use polycbf_proto::Geometry;
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    use super::*;
    use crate::loadgen::live;
    use crate::loadgen::world::warehouse;

    /// A run of one robot in the warehouse on `geometry` (on circles, sent to the disc-cut
    /// copy as `execute` sends it) that reached `reached` goals, gave `abandoned` up and
    /// was `contacts` ticks in contact.
    fn run(geometry: Geometry, reached: u64, abandoned: u64, contacts: u64) -> Report {
        let map = match geometry {
            Geometry::Polygons => "warehouse".to_string(),
            Geometry::Circles => crate::loadgen::discs::disc_map_name("warehouse"),
        };
        let config = LoadConfig {
            map,
            geometry,
            ..LoadConfig::default()
        };
        let mut robot = Robot::new(0, vec![1.0, 1.0, 0.0], [5.0, 1.0], StdRng::seed_from_u64(1));
        robot.goals_reached = reached;
        robot.goals_abandoned = abandoned;
        robot.collisions = contacts;
        robot.robot_collisions = contacts;
        Report::new(
            &config,
            Target::Service,
            &warehouse(),
            &[robot],
            &live(),
            1.0,
            vec![1],
        )
    }

    /// The row `name` of `table`, its values split on runs of two spaces.
    fn row(table: &str, name: &str) -> Vec<String> {
        let line = (table.lines())
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no row {name:?} in\n{table}"));
        (line[name.len()..].split("  "))
            .map(str::trim)
            .filter(|v| !v.is_empty())
            .map(String::from)
            .collect()
    }

    /// A circles baseline is in the JSON as `circles`, with the goals ratio as
    /// `exact_over_circles`, each run saying its `geometry`; without one, both are null.
    #[test]
    fn the_circles_baseline_is_in_the_json() {
        let exact = run(Geometry::Polygons, 6, 1, 0);
        let circles = run(Geometry::Circles, 4, 3, 2);
        let report = LoadReport::new(exact.clone(), None, None, Some(circles));
        // 6 / 4 is exact in binary.
        assert_eq!(report.exact_over_circles, Some(1.5));
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["service"]["geometry"], "polygons");
        assert_eq!(json["circles"]["geometry"], "circles");
        assert_eq!(json["circles"]["goals_reached"], 4);
        assert_eq!(json["circles"]["goals_abandoned"], 3);
        assert_eq!(json["circles"]["robot_collisions"], 2);
        assert_eq!(json["exact_over_circles"], 1.5);
        // The circles run names the map its requests went to, beside the one it was
        // checked in.
        assert_eq!(json["service"]["service_map"], "warehouse");
        assert_eq!(json["circles"]["service_map"], "warehouse-discs");
        assert_eq!(json["circles"]["map"], "warehouse");
        assert!(json["peers_off"].is_null() && json["goals_ratio"].is_null());
        let alone = serde_json::to_value(LoadReport::new(exact, None, None, None)).unwrap();
        assert!(alone["circles"].is_null(), "{}", alone["circles"]);
        assert!(alone["exact_over_circles"].is_null());
    }

    /// A circles run that reached no goal has no ratio, and the JSON says null.
    #[test]
    fn no_goal_on_circles_has_no_ratio() {
        let exact = run(Geometry::Polygons, 6, 1, 0);
        let report = LoadReport::new(exact, None, None, Some(run(Geometry::Circles, 0, 5, 0)));
        assert_eq!(report.exact_over_circles, None);
        let json = serde_json::to_value(&report).unwrap();
        assert!(json["exact_over_circles"].is_null());
        assert_eq!(json["circles"]["goals_reached"], 0);
        assert!(report.table().contains("circles reached no goal\n"));
    }

    /// The table puts the circles run in a column of its own beside the service's, with
    /// its goals, give-ups and contact ticks, and the ratio under the table.
    #[test]
    fn the_table_shows_the_circles_run_beside_the_service() {
        let exact = run(Geometry::Polygons, 6, 1, 0);
        let circles = run(Geometry::Circles, 4, 3, 2);
        let table = LoadReport::new(exact, None, None, Some(circles)).table();
        let header: Vec<&str> = table.lines().next().unwrap().split_whitespace().collect();
        assert_eq!(header, ["service", "circles"], "{table}");
        assert_eq!(row(&table, "geometry"), ["polygons", "circles"]);
        assert_eq!(row(&table, "service map"), ["warehouse", "warehouse-discs"]);
        assert_eq!(row(&table, "goals reached / given up"), ["6 / 1", "4 / 3"]);
        assert_eq!(
            row(&table, "collisions (own check)"),
            ["0 ticks, 0 robots", "2 ticks, 1 robots"]
        );
        assert_eq!(row(&table, "  obstacle / robot ticks"), ["0 / 0", "0 / 2"]);
        assert!(
            table.contains("goals reached over the circles run's: 1.50\n"),
            "{table}"
        );
        assert!(!table.contains("circles reached no goal"), "{table}");
        assert!(!table.contains("peers-off"), "{table}");
    }

    /// The sides and the gaps are in the JSON and the table: the worst robot's gap, the
    /// p99 over robots, and the robots past 100 ms.
    #[test]
    fn the_report_has_the_sides_and_the_gaps() {
        let config = LoadConfig {
            robots: 3,
            ..LoadConfig::default()
        };
        let robots: Vec<Robot> = [20, 150, 101]
            .into_iter()
            .enumerate()
            .map(|(k, gap)| {
                let mut robot =
                    Robot::new(k, vec![1.0, 1.0, 0.0], [5.0, 1.0], StdRng::seed_from_u64(1));
                robot.gaps.record(Duration::ZERO, None);
                robot.gaps.close(Duration::from_millis(gap));
                robot
            })
            .collect();
        let report = Report::new(
            &config,
            Target::Service,
            &warehouse(),
            &robots,
            &live(),
            1.0,
            vec![2, 1],
        );
        // Whole milliseconds: exact in f64.
        assert_eq!((report.worst_gap_ms, report.gap_p99_ms), (150.0, 150.0));
        assert_eq!(report.robots_gap_over_100ms, 2);
        let json = serde_json::to_value(LoadReport::new(report.clone(), None, None, None)).unwrap();
        let service = &json["service"];
        assert_eq!(service["sides"], serde_json::json!([2, 1]));
        assert_eq!(service["worst_gap_ms"], 150.0);
        assert_eq!(service["gap_p99_ms"], 150.0);
        assert_eq!(service["robots_gap_over_100ms"], 2);
        let table = LoadReport::new(report, None, None, None).table();
        assert_eq!(row(&table, "sides (robots each)"), ["2 / 1"]);
        assert_eq!(
            row(&table, "reply gap worst / p99 of robots ms"),
            ["150.0 / 150.0"]
        );
        assert_eq!(row(&table, "robots with a gap over 100 ms"), ["2 of 3"]);
    }

    #[test]
    fn groups_thousands() {
        assert_eq!(group(0), "0");
        assert_eq!(group(999), "999");
        assert_eq!(group(1000), "1,000");
        assert_eq!(group(1_234_567), "1,234,567");
    }

    #[test]
    fn timeline_grows_with_the_run() {
        let mut t = Timeline::default();
        t.add_ok(2);
        t.add_misses(0, 3);
        assert_eq!(t.ok, vec![0, 0, 1]);
        assert_eq!(t.misses, vec![3, 0, 0]);
    }
}
