//! What a library user gets: `polycbf-client` is the typed client alone, and the command
//! line pulls in the server only for its default `embedded` feature.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The crates `cargo tree` lists for `args`, by name, normal dependencies only.
fn tree(args: &[&str]) -> BTreeSet<String> {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none"])
        .args(args)
        .current_dir(workspace())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

/// The client depends on the wire messages, Zenoh, tokio, serde and thiserror, and on
/// nothing the load generator, the plots or the server bring.
#[test]
fn the_client_depends_on_none_of_the_command_lines_crates() {
    let direct = tree(&["-p", "polycbf-client", "--depth", "1"]);
    let allowed = [
        "polycbf-client",
        "polycbf-proto",
        "zenoh",
        "tokio",
        "serde",
        "serde_json",
        "thiserror",
    ];
    let extra: Vec<_> = direct
        .iter()
        .filter(|c| !allowed.contains(&c.as_str()))
        .collect();
    assert!(extra.is_empty(), "polycbf-client depends on {extra:?}");
    let all = tree(&["-p", "polycbf-client"]);
    assert!(all.contains("polycbf-proto"), "{all:?}");
    let heavy = [
        "polycbf-server",
        "polycbf-cli",
        "plotters",
        "png",
        "dejavu",
        "indicatif",
        "hdrhistogram",
        "parry2d-f64",
        "rayon",
    ];
    let found: Vec<_> = heavy.iter().filter(|c| all.contains(**c)).collect();
    assert!(found.is_empty(), "polycbf-client pulls in {found:?}");
}

/// Without its default `embedded` feature the command line does not depend on the server.
#[test]
fn the_command_line_without_embedded_does_not_depend_on_the_server() {
    let all = tree(&["-p", "polycbf-cli", "--no-default-features"]);
    assert!(all.contains("polycbf-client"), "{all:?}");
    assert!(!all.contains("polycbf-server"), "{all:?}");
    let with = tree(&["-p", "polycbf-cli"]);
    assert!(with.contains("polycbf-server"), "{with:?}");
}
