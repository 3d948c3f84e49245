//! Error messages printed by the binary: each cause once, outermost first, the file named.
mod common;
use common::dogsync;

fn out(name: &str) -> String {
    format!("{}/{name}", env!("CARGO_TARGET_TMPDIR"))
}

/// Run a command that must fail; its stderr.
fn fails(args: &[&str]) -> String {
    let (code, _, err) = dogsync(args);
    assert_ne!(code, 0, "{args:?} succeeded: {err}");
    err
}

#[test]
fn a_missing_file_is_named_and_its_os_error_printed_once() {
    let bench_out = out("chain-bench.log");
    let asc_out = out("chain-convert.asc");
    let cases: Vec<Vec<&str>> = vec![
        vec![
            "bench-session",
            "--config",
            "missing.toml",
            "--out",
            &bench_out,
        ],
        vec!["validate", "--config", "missing.toml"],
        vec!["gateway", "--config", "missing.toml"],
        vec!["plant", "--config", "missing.toml"],
        vec!["decode", "--json", "missing.log"],
        vec!["decode", "--json", "missing.blf"],
        vec!["convert", "missing.blf", &asc_out],
        vec!["identify", "missing.log"],
        vec!["diagnose", "missing.log"],
    ];
    for args in cases {
        let err = fails(&args);
        let file = args.iter().find(|a| a.starts_with("missing.")).unwrap();
        assert!(err.contains(file), "{args:?}: the file is not named: {err}");
        assert_eq!(
            err.matches("No such file or directory").count(),
            1,
            "{args:?}: the OS error is not printed exactly once: {err}"
        );
    }
}

#[test]
fn a_malformed_scenario_prints_the_parser_error_once() {
    let dir = out("chain-toml");
    std::fs::create_dir_all(&dir).unwrap();
    let bad = format!("{dir}/bad.toml");
    std::fs::write(&bad, "garbage = [\n").unwrap();
    let bench_out = format!("{dir}/out.log");
    let err = fails(&["bench-session", "--config", &bad, "--out", &bench_out]);
    assert!(
        err.contains("invalid bench scenario") && err.contains("bad.toml"),
        "{err}"
    );
    assert_eq!(err.matches("unclosed array").count(), 1, "{err}");
}

/// Errors whose message has always ended with its reason print the reason on their line, once:
/// the whole of stderr, as a user sees it.
#[test]
fn read_scenario_session_and_dbc_errors_print_their_reason_on_their_line() {
    let dir = out("chain-line");
    std::fs::create_dir_all(&dir).unwrap();
    let no_dog = format!("{dir}/no-dog.dbc");
    let gearbox = std::fs::read_to_string(common::repo("dbc/gearbox.dbc")).unwrap();
    let kept: String = gearbox
        .lines()
        .filter(|l| !l.contains("SG_ DogEnable"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&no_dog, kept).unwrap();
    let scenario = format!("{dir}/steps.toml");
    std::fs::write(
        &scenario,
        "name = \"x\"\nend_s = 1.0\n[initial]\ngear = 13\n[[step]]\nat_s = 0.5\ngear = 1\n[[step]]\nat_s = 0.25\nsilence_sensors_s = 0.0\n",
    )
    .unwrap();
    let bench = format!("{dir}/bench.toml");
    std::fs::write(&bench, "[session]\nspinup_rpm = [900.0, 800.0]\n").unwrap();
    let log = format!("{dir}/out.log");
    let cases: Vec<(Vec<&str>, String)> = vec![
        (
            vec!["gateway", "--config", "missing.toml"],
            "Error: cannot read configuration missing.toml: No such file or directory (os error 2)\n".into(),
        ),
        (
            vec!["plant", "--config", "config/plant.toml", "--scenario", "missing.toml"],
            "Error: cannot read scenario missing.toml: No such file or directory (os error 2)\n".into(),
        ),
        (
            vec!["sync-session", "--config", "missing.toml", "--out", &log],
            "Error: cannot read missing.toml: No such file or directory (os error 2)\n".into(),
        ),
        (
            vec!["plant", "--config", "config/plant.toml", "--scenario", &scenario],
            format!(
                "Error: invalid scenario {scenario}:\n  - initial.gear = 13 must be 0..=12\n  - step 2: at_s = 0.25 is earlier than the previous step (0.5); steps must be in time order\n  - step 2: silence_sensors_s = 0 must be a positive duration\n"
            ),
        ),
        (
            vec!["bench-session", "--config", &bench, "--out", &log],
            format!(
                "Error: invalid bench scenario {bench}: session.spinup_rpm = [900.0, 800.0] must be increasing within (100, 3000)\n"
            ),
        ),
        (
            vec![
                "replay",
                "tests/data/closed-loop.log",
                "--offline",
                "--json",
                "--dbc",
                "dbc/vehicle.dbc",
                &no_dog,
            ],
            "Error: the DBC lacks GW_CSB_CMD.DogEnable: message GW_CSB_CMD has no signal named DogEnable\n".into(),
        ),
    ];
    for (args, want) in cases {
        assert_eq!(fails(&args), want, "{args:?}");
    }
}

/// A malformed session or scenario file prints the TOML error after the file's name, once.
#[test]
fn a_malformed_session_or_scenario_prints_the_toml_error_on_its_line() {
    let dir = out("chain-toml-line");
    std::fs::create_dir_all(&dir).unwrap();
    let bad = format!("{dir}/bad.toml");
    std::fs::write(&bad, "garbage = [\n").unwrap();
    let log = format!("{dir}/out.log");
    for (args, head) in [
        (
            vec!["sync-session", "--config", &bad, "--out", &log],
            format!("Error: invalid session {bad}: TOML parse error at line 1, column 12\n"),
        ),
        (
            vec!["plant", "--config", "config/plant.toml", "--scenario", &bad],
            format!("Error: cannot read scenario {bad}: TOML parse error at line 1, column 12\n"),
        ),
        (
            vec!["gateway", "--config", &bad],
            format!(
                "Error: cannot read configuration {bad}: TOML parse error at line 1, column 12\n"
            ),
        ),
    ] {
        let err = fails(&args);
        assert!(err.starts_with(&head), "{args:?}: {err}");
        assert_eq!(err.matches("unclosed array").count(), 1, "{args:?}: {err}");
        assert!(!err.contains("Caused by"), "{args:?}: {err}");
    }
}
