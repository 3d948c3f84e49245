//! `dogsync validate`: a gateway configuration it accepts is one the gateway starts with; one the
//! gateway refuses at start-up (its DBC leaves the TX gate without a safe value) it reports, with the
//! gateway's own reason.

mod common;
use common::{dogsync, repo};
use std::path::{Path, PathBuf};

/// A copy of config/gateway.toml in a fresh directory whose gearbox DBC is `gearbox_dbc`.
fn gateway_config(name: &str, gearbox_dbc: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("dogsync-validate-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let dbc = dir.join("gearbox.dbc");
    std::fs::write(&dbc, gearbox_dbc).unwrap();
    let text = std::fs::read_to_string(repo("config/gateway.toml"))
        .unwrap()
        .replace(
            "\"../dbc/vehicle.dbc\"",
            &format!("\"{}\"", repo("dbc/vehicle.dbc").display()),
        )
        .replace("\"../dbc/gearbox.dbc\"", &format!("\"{}\"", dbc.display()))
        .replace(
            "\"gearbox.toml\"",
            &format!("\"{}\"", repo("config/gearbox.toml").display()),
        );
    let file = dir.join("gateway.toml");
    std::fs::write(&file, text).unwrap();
    (dir, file)
}

fn contract_gearbox_dbc() -> String {
    std::fs::read_to_string(repo("dbc/gearbox.dbc")).unwrap()
}

fn validate(file: &Path) -> (i32, String, String) {
    dogsync([
        "validate",
        "--config",
        file.to_str().unwrap(),
        "--kind",
        "gateway",
    ])
}

#[test]
fn the_contract_configuration_is_valid() {
    let (dir, file) = gateway_config("contract", &contract_gearbox_dbc());
    let (code, out, err) = validate(&file);
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        out.trim(),
        format!("{}: valid Gateway configuration", file.display())
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_dbc_without_a_safe_duty_fails_validation_with_the_reason_the_gateway_gives() {
    // The solenoid duty may no longer be 0 %: the gate's safe frame (exhaust) cannot be encoded.
    let contract = contract_gearbox_dbc();
    let dbc = contract.replace(
        "SG_ CsbSolenoidDuty : 0|8@1+ (0.4,0) [0|100]",
        "SG_ CsbSolenoidDuty : 0|8@1+ (0.4,0) [10|100]",
    );
    assert_ne!(dbc, contract, "the contract DBC's duty signal changed");
    let (dir, file) = gateway_config("no-safe-duty", &dbc);

    let (code, _, err) = validate(&file);
    assert_eq!(code, 1, "{err}");
    let mut lines = err.lines();
    assert_eq!(
        lines.next(),
        Some(format!("{} is not a valid Gateway configuration:", file.display()).as_str())
    );
    let problem = lines.next().expect("the problem is printed");
    assert!(problem.contains("CsbSolenoidDuty"), "{problem}");
    assert_eq!(lines.next(), None, "{err}");

    // The gateway refuses the same file at start-up, before any bus is opened, for the same reason.
    let (code, _, err) = dogsync(["gateway", "--config", file.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(err.contains(problem), "gateway: {err}\nvalidate: {problem}");
    let _ = std::fs::remove_dir_all(dir);
}
