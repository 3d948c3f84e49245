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
