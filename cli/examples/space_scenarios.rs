//! Writes the scenario files in space, `scenarios/space/*.json`, from the core's scenarios
//! (`polycbf_core::space::{window, recovery, swap8}`), with the outcome each is held to.
//!
//! `cargo run -p polycbf-cli --example space_scenarios` (from the repository's root).

use std::path::Path;

use polycbf_cli::space_scenario::{SpaceExpect, SpaceScenarioFile};
use polycbf_core::space::{recovery, swap8, window, SpaceGeometry};

fn main() -> anyhow::Result<()> {
    let dir = Path::new("scenarios/space");
    std::fs::create_dir_all(dir)?;
    let expect = |reached: usize, collision_free: bool| SpaceExpect {
        reached: Some(reached),
        collision_free,
    };
    let mut spheres = window(SpaceGeometry::Spheres);
    spheres.name = "window_spheres".into();
    for (scenario, expect) in [
        (window(SpaceGeometry::Polyhedra), expect(1, true)),
        (spheres, expect(0, true)),
        // It starts in collision: leaving the box is what it is held to.
        (recovery(), expect(1, false)),
        (swap8(), expect(8, true)),
    ] {
        let file = SpaceScenarioFile::of(&scenario, expect);
        let path = dir.join(format!("{}.json", scenario.name));
        std::fs::write(&path, serde_json::to_string_pretty(&file)? + "\n")?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
