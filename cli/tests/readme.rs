//! Every command README.md and `docs/*.md` show runs as written. `polycbf` commands run
//! for real, cut short (`--seconds` at most 0.5, `--robots` at most 20, outputs in a
//! temporary directory); a placeholder such as `N` or `T` becomes a small number. Server
//! and example commands are checked as far as a test can without running them for minutes:
//! the binary answers `--help`, the example or bench exists in the package named, the
//! script or file is there.

use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// README.md, then every `docs/*.md` in name order.
fn documents() -> Vec<PathBuf> {
    let mut docs: Vec<PathBuf> = std::fs::read_dir(workspace().join("docs"))
        .unwrap()
        .map(|entry| entry.unwrap().path())
        .filter(|path| path.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    docs.insert(0, workspace().join("README.md"));
    docs
}

/// The commands in every document: lines of their `sh` blocks, and inline code that
/// starts as a command does. A synopsis (`[--out DIR]`, `exact|clarabel`) is not a
/// command, nor is a subcommand's bare name (`polycbf loadgen`).
fn readme_commands() -> Vec<String> {
    let mut commands: Vec<String> = Vec::new();
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).unwrap();
        for command in document_commands(&text) {
            // A command shown twice (the demo, in the README and in the benchmarks) runs once.
            if !commands.contains(&command) {
                commands.push(command);
            }
        }
    }
    commands
}

/// The commands in one document's `text`.
fn document_commands(text: &str) -> Vec<String> {
    let mut commands = Vec::new();
    let mut prose = String::new();
    let mut fence: Option<String> = None;
    for line in text.lines() {
        match &fence {
            Some(_) if line.starts_with("```") => fence = None,
            Some(lang) => {
                let command = line.split(" #").next().unwrap_or("").trim();
                if lang == "sh" && !command.is_empty() {
                    commands.push(command.to_string());
                }
            }
            None if line.starts_with("```") => fence = Some(line[3..].trim().to_string()),
            None => {
                prose.push_str(line);
                prose.push('\n');
            }
        }
    }
    // Inline code may run over a line break.
    for (k, span) in prose.split('`').enumerate() {
        let span = span.split_whitespace().collect::<Vec<_>>().join(" ");
        let starts = [
            "cargo run",
            "cargo bench",
            "polycbf ",
            "scripts/",
            "python python/",
        ];
        if k % 2 == 1
            && starts.iter().any(|s| span.starts_with(s))
            && !span.contains('[')
            && !span.contains('|')
            && !(span.starts_with("polycbf ") && span.split(' ').count() < 3)
        {
            commands.push(span);
        }
    }
    commands
}

/// The placeholders the documented commands use, and what the test puts in their place.
fn fill(word: &str) -> String {
    match word {
        "N" => "20".into(),
        "T" => "0.5".into(),
        other => other.into(),
    }
}

fn polycbf(args: &[String], scratch: &Path) {
    let mut args: Vec<String> = args.iter().map(|a| fill(a)).collect();
    let sub = args[0].clone();
    let cap = |args: &mut Vec<String>, flag: &str, most: f64| {
        if let Some(k) = args.iter().position(|a| a == flag) {
            let v: f64 = args[k + 1].parse().unwrap();
            args[k + 1] = v.min(most).to_string();
        } else {
            args.extend([flag.to_string(), most.to_string()]);
        }
    };
    let embedded = args.contains(&"--embedded".to_string());
    match sub.as_str() {
        // A router runs until stopped, `status` and a load run without --embedded need a
        // deployment: their flags are checked as clap reads them, before the help.
        "router" | "status" => args.push("--help".into()),
        "loadgen" if !embedded => args.push("--help".into()),
        "demo" | "loadgen" => {
            cap(&mut args, "--seconds", 0.5);
            cap(&mut args, "--robots", 20.0);
            if sub == "demo" {
                args.extend(["--out".into(), scratch.join("demo").display().to_string()]);
            } else {
                args.push("--quiet".into());
            }
        }
        "sim" => {
            if let Some(k) = args.iter().position(|a| a == "--out") {
                args[k + 1] = scratch.join("sim").display().to_string();
            }
        }
        other => panic!("the docs run `polycbf {other}`, which this test does not know"),
    }
    let out = Command::new(env!("CARGO_BIN_EXE_polycbf"))
        .args(&args)
        .current_dir(workspace())
        .output()
        .unwrap();
    // A load run that ends in its report ran as written, whatever it found: exit 1 is
    // its verdict that the independent check saw a contact (the benchmarks show such runs).
    let reported = matches!(sub.as_str(), "demo" | "loadgen")
        && out.status.code() == Some(1)
        && String::from_utf8_lossy(&out.stdout).contains("collisions (own check)");
    assert!(
        out.status.success() || reported,
        "polycbf {}: {}\n{}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `cargo run [--release] -p PKG [--example NAME] [-- ARGS]`.
fn cargo_run(words: &[&str], scratch: &Path) {
    let package = words[words.iter().position(|w| *w == "-p").unwrap() + 1];
    let args: Vec<String> = match words.iter().position(|w| *w == "--") {
        Some(k) => words[k + 1..].iter().map(|w| w.to_string()).collect(),
        None => Vec::new(),
    };
    if let Some(k) = words.iter().position(|w| *w == "--example") {
        let dir = package.trim_start_matches("polycbf-");
        let file = workspace()
            .join(dir)
            .join("examples")
            .join(format!("{}.rs", words[k + 1]));
        assert!(file.exists(), "{} is not there", file.display());
        return;
    }
    match package {
        "polycbf-cli" => polycbf(&args, scratch),
        "polycbf-server" => {
            // The server runs until stopped; its binary is built beside `polycbf`.
            let bin = Path::new(env!("CARGO_BIN_EXE_polycbf")).with_file_name("polycbf-server");
            assert!(
                bin.exists(),
                "{} is not built: run the workspace's tests (scripts/test)",
                bin.display()
            );
            let out = Command::new(bin)
                .args(&args)
                .arg("--help")
                .output()
                .unwrap();
            assert!(out.status.success(), "polycbf-server {args:?} --help");
        }
        other => panic!("cargo run -p {other}: no such binary package"),
    }
}

#[test]
fn every_readme_command_runs_as_written() {
    let commands = readme_commands();
    assert!(commands.len() >= 10, "found only {commands:?}");
    let scratch = tempfile::tempdir().unwrap();
    for command in &commands {
        let words: Vec<&str> = command.split_whitespace().collect();
        match words.as_slice() {
            ["cargo", "run", ..] => cargo_run(&words, scratch.path()),
            ["cargo", "bench", "-p", package, "--bench", name, ..] => {
                let dir = package.trim_start_matches("polycbf-");
                let manifest =
                    std::fs::read_to_string(workspace().join(dir).join("Cargo.toml")).unwrap();
                assert!(
                    manifest.contains(&format!("name = \"{name}\"")),
                    "{package} has no bench {name}"
                );
            }
            ["polycbf", rest @ ..] => {
                let args: Vec<String> = rest.iter().map(|w| w.to_string()).collect();
                polycbf(&args, scratch.path());
            }
            // `ROBOTS=50 scripts/replicas-run`: the environment before the script.
            [first, .., script] if first.contains('=') && script.starts_with("scripts/") => {
                assert!(workspace().join(script).is_file(), "{script} is not there");
            }
            [dir] if dir.ends_with('/') => {
                assert!(workspace().join(dir).is_dir(), "{dir} is not there");
            }
            [script, ..] if script.starts_with("scripts/") => {
                assert!(workspace().join(script).is_file(), "{script} is not there");
            }
            ["python", file, ..] => assert!(workspace().join(file).is_file(), "{file}"),
            ["pip", "install", path] => {
                assert!(
                    workspace().join(path).join("pyproject.toml").is_file(),
                    "{path}"
                )
            }
            _ => panic!("the docs show `{command}`, which this test does not know"),
        }
    }
}
