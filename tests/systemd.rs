//! The systemd unit and networkd files in `systemd/`: `systemd-analyze verify` (and its offline
//! security score) on the gateway unit, and a key check of the `.netdev`/`.network` files, which
//! `systemd-analyze` cannot verify.
mod common;
use common::repo;

use std::path::{Path, PathBuf};
use std::process::Command;

fn have_systemd_analyze() -> bool {
    Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The unit with its binary path pointed at the freshly built `dogsync` (verify checks executables).
fn unit_in_tmp(test: &str) -> (PathBuf, PathBuf) {
    let text = std::fs::read_to_string(repo("systemd/dogsync-gateway.service")).unwrap();
    let text = text.replace("/usr/local/bin/dogsync", env!("CARGO_BIN_EXE_dogsync"));
    let dir = std::env::temp_dir().join(format!("dogsync-sdv-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let unit = dir.join("dogsync-gateway.service");
    std::fs::write(&unit, text).unwrap();
    (dir, unit)
}

#[test]
fn gateway_unit_passes_systemd_analyze_verify_without_warnings() {
    if !have_systemd_analyze() {
        eprintln!(
            "SKIPPED: systemd-analyze is not installed (tests/all.sh installs the systemd package)"
        );
        return;
    }
    let (dir, unit) = unit_in_tmp("verify");
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // verify only warns about unknown keys or bad values: any line about our unit is a failure.
    let ours: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("dogsync-gateway.service") || l.contains("Unknown"))
        .collect();
    std::fs::remove_dir_all(&dir).ok();
    assert!(
        out.status.success(),
        "systemd-analyze verify failed:\n{stderr}"
    );
    assert!(
        ours.is_empty(),
        "systemd-analyze verify warnings:\n{stderr}"
    );
}

#[test]
fn verify_catches_a_misspelt_key() {
    // Guards the test above: a typo in the unit must show up in its warning filter.
    if !have_systemd_analyze() {
        eprintln!("SKIPPED: systemd-analyze is not installed");
        return;
    }
    let (dir, unit) = unit_in_tmp("typo");
    let text = std::fs::read_to_string(&unit).unwrap();
    std::fs::write(&unit, text.replace("WatchdogSec=", "WatchdogSc=")).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("WatchdogSc"), "{stderr}");
}

#[test]
fn gateway_unit_is_hardened() {
    let text = std::fs::read_to_string(repo("systemd/dogsync-gateway.service")).unwrap();
    for line in [
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "ExecStartPre=/usr/local/bin/dogsync validate --config",
        "RestrictAddressFamilies=AF_CAN AF_NETLINK AF_UNIX",
        "ExecReload=/bin/kill -HUP $MAINPID",
    ] {
        assert!(text.contains(line), "unit lacks {line}");
    }
    if !have_systemd_analyze() {
        eprintln!("SKIPPED: security score (systemd-analyze is not installed)");
        return;
    }
    let (dir, unit) = unit_in_tmp("security");
    // Exposure score 0 (locked down) … 10 (unprotected); --threshold is in tenths. Require ≤ 2.0 "OK".
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=yes", "--threshold=20", "--no-pager"])
        .arg(&unit)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().unwrap_or("").to_string();
    assert!(
        out.status.success(),
        "exposure above 2.0: {last}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{last}");
}

/// Section → allowed keys for the networkd files we ship (systemd.netdev(5), systemd.network(5)).
fn allowed(section: &str) -> &'static [&'static str] {
    match section {
        "NetDev" => &["Name", "Kind", "Description", "MTUBytes"],
        "Match" => &["Name"],
        "Link" => &["RequiredForOnline", "ActivationPolicy", "MTUBytes"],
        "Network" => &[
            "ConfigureWithoutCarrier",
            "LinkLocalAddressing",
            "IPv6AcceptRA",
        ],
        _ => &[],
    }
}

fn parse_ini(path: &Path) -> Vec<(String, String, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut section = String::new();
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') || l.starts_with(';') {
            continue;
        }
        if let Some(s) = l.strip_prefix('[').and_then(|s| s.strip_suffix(']')) {
            section = s.to_string();
            continue;
        }
        let (k, v) = l
            .split_once('=')
            .unwrap_or_else(|| panic!("{}:{}: not key=value: {l}", path.display(), n + 1));
        let k = k.trim();
        assert!(
            allowed(&section).contains(&k),
            "{}:{}: key {k} is not known in [{section}]",
            path.display(),
            n + 1
        );
        out.push((section.clone(), k.to_string(), v.trim().to_string()));
    }
    out
}

#[test]
fn vcan_networkd_files_create_and_raise_both_interfaces() {
    for n in 0..2 {
        let name = format!("vcan{n}");
        let netdev = parse_ini(&repo(&format!("systemd/80-{name}.netdev")));
        let get = |kv: &[(String, String, String)], s: &str, k: &str| {
            kv.iter()
                .find(|(a, b, _)| a == s && b == k)
                .map(|x| x.2.clone())
        };
        assert_eq!(
            get(&netdev, "NetDev", "Name").as_deref(),
            Some(name.as_str())
        );
        assert_eq!(get(&netdev, "NetDev", "Kind").as_deref(), Some("vcan"));
        let network = parse_ini(&repo(&format!("systemd/80-{name}.network")));
        assert_eq!(
            get(&network, "Match", "Name").as_deref(),
            Some(name.as_str())
        );
        assert_eq!(
            get(&network, "Link", "ActivationPolicy").as_deref(),
            Some("always-up")
        );
    }
}
