//! Stable-Rust fuzz tier: every target of `dogsync_fuzz_targets` (fuzz/targets) over the committed corpus
//! (`fuzz/corpus/<target>/`, which cargo-fuzz grows) plus seeded random and mutated inputs.
//! The long runs (≥ 10 million executions per target) are the cargo-fuzz ones in docs/reliability.md.
//!
//! A failure prints the target, the seed and the input (hex) so it can be turned into a regression.

use dogsync_base::rng::Rng;
use dogsync_fuzz_targets::TARGETS;
use std::path::Path;

/// Tokens that matter to the parsers (candump, DBC, TOML, numbers) spliced into mutations.
const TOKENS: &[&[u8]] = &[
    b"#",
    b"##",
    b"#R",
    b"_",
    b"(",
    b")",
    b".",
    b" ",
    b"\t",
    b"\n",
    b"\r\n",
    b"[8]",
    b"[64]",
    b"[08]",
    b"remote request",
    b"TX B E ",
    b"20000000",
    b"1FFFFFFF",
    b"7FF",
    b"FF",
    b"BO_ ",
    b" SG_ ",
    b" : ",
    b"|",
    b"@1+",
    b"@0-",
    b"@1-",
    b"(1,0)",
    b"[0|0]",
    b"\"\"",
    b"SG_MUL_VAL_",
    b"m0",
    b"M",
    b"VAL_ ",
    b"BA_ ",
    b"=",
    b"[",
    b"]",
    b"[[gears]]",
    b"[timing]",
    b"[j1939]",
    b"DOGSYNC__",
    b"TIMING__CYCLE_S=",
    b"J1939__ADDRESS=",
    b"INTERFACES__VEHICLE=",
    b"1e308",
    b"-1e308",
    b"nan",
    b"inf",
    b"-0",
    b"0x",
    b"18446744073709551615",
    b"4294967295",
    b"65",
    b"999999999",
    b"\xff",
    b"\x00",
    b"\xc3\xa9",
];

fn below(r: &mut Rng, n: usize) -> usize {
    if n == 0 {
        0
    } else {
        (r.next_u64() % n as u64) as usize
    }
}

/// One libFuzzer-style mutation (1–4 stacked edits) of `base`, optionally spliced with `other`.
fn mutate(r: &mut Rng, base: &[u8], other: &[u8], max_len: usize) -> Vec<u8> {
    let mut v = base.to_vec();
    for _ in 0..1 + below(r, 4) {
        match below(r, 9) {
            0 if !v.is_empty() => {
                let i = below(r, v.len());
                v[i] ^= 1 << below(r, 8);
            }
            1 if !v.is_empty() => {
                let i = below(r, v.len());
                v[i] = r.next_u64() as u8;
            }
            2 => {
                let i = below(r, v.len() + 1);
                v.insert(i, r.next_u64() as u8);
            }
            3 if !v.is_empty() => {
                let i = below(r, v.len());
                let n = 1 + below(r, (v.len() - i).min(16));
                v.drain(i..i + n);
            }
            4 => {
                let t = TOKENS[below(r, TOKENS.len())];
                let i = below(r, v.len() + 1);
                v.splice(i..i, t.iter().copied());
            }
            5 if !v.is_empty() => {
                // duplicate a chunk
                let i = below(r, v.len());
                let n = 1 + below(r, (v.len() - i).min(32));
                let chunk = v[i..i + n].to_vec();
                let j = below(r, v.len() + 1);
                v.splice(j..j, chunk);
            }
            6 if !other.is_empty() => {
                // splice: our head + their tail
                let i = below(r, v.len() + 1);
                let j = below(r, other.len());
                v.truncate(i);
                v.extend_from_slice(&other[j..]);
            }
            7 if !v.is_empty() => {
                // replace a digit run by an extreme number
                let i = below(r, v.len());
                let t: &[u8] = [
                    &b"0"[..],
                    b"4294967296",
                    b"99999999999999999999",
                    b"-1",
                    b"1e-400",
                ][below(r, 5)];
                v.splice(i..(i + 1).min(v.len()), t.iter().copied());
            }
            _ => {
                let i = below(r, v.len() + 1);
                let n = below(r, 8);
                for _ in 0..n {
                    v.insert(i.min(v.len()), r.next_u64() as u8);
                }
            }
        }
    }
    v.truncate(max_len);
    v
}

fn corpus(target: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("corpus {}: {e}", dir.display()))
        .map(|e| e.expect("corpus entry").path())
        .collect();
    files.sort();
    files
        .iter()
        .map(|p| std::fs::read(p).expect("corpus file"))
        .collect()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Run `f(input)`, turning a panic into a report with the input.
fn run_one(target: &str, f: fn(&[u8]), input: &[u8], what: &str) {
    let r = std::panic::catch_unwind(|| f(input));
    if let Err(e) = r {
        let msg = e
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        panic!(
            "fuzz target {target} failed on {what}: {msg}\ninput ({} bytes, hex): {}",
            input.len(),
            hex(input)
        );
    }
}

/// Executions per target: the text parsers that go through can-dbc / the `config` crate are slower.
fn budget(target: &str) -> usize {
    match target {
        "dbc_parse" => 20_000,
        "params_toml" => 20_000,
        "daemon_config" => 3_000,
        // whole log files through reader, writer and reader again
        "log_asc" => 20_000,
        "log_blf" => 20_000,
        "log_mf4" => 10_000,
        _ => 150_000,
    }
}

fn run_target(name: &str, f: fn(&[u8])) -> usize {
    let seeds = corpus(name);
    assert!(!seeds.is_empty(), "corpus of {name} is empty");
    for (i, s) in seeds.iter().enumerate() {
        run_one(name, f, s, &format!("corpus entry {i}"));
    }
    let seed = 0xD065_0000 ^ name.len() as u64 ^ (name.as_bytes()[0] as u64) << 8;
    let mut r = Rng::new(seed);
    let max_len = seeds.iter().map(Vec::len).max().unwrap_or(0).max(64) * 2;
    let n = budget(name);
    for k in 0..n {
        let input = if k % 10 == 0 {
            // pure random bytes
            let len = below(&mut r, 96);
            (0..len).map(|_| r.next_u64() as u8).collect()
        } else {
            let a = &seeds[below(&mut r, seeds.len())];
            let b = &seeds[below(&mut r, seeds.len())];
            mutate(&mut r, a, b, max_len)
        };
        run_one(name, f, &input, &format!("mutation {k} (seed {seed:#x})"));
    }
    seeds.len() + n
}

macro_rules! target_test {
    ($t:ident) => {
        #[test]
        fn $t() {
            let (name, f) = *TARGETS
                .iter()
                .find(|(n, _)| *n == stringify!($t))
                .expect("target is registered in dogsync_fuzz_targets::TARGETS");
            let n = run_target(name, f);
            eprintln!("fuzz target {name}: {n} inputs, no failure");
        }
    };
}

target_test!(candump_line);
target_test!(dbc_parse);
target_test!(frame_decode);
target_test!(j1939_id);
target_test!(params_toml);
target_test!(daemon_config);
target_test!(log_asc);
target_test!(log_blf);
target_test!(log_mf4);

/// The daemon_config seeds `gateway-repo` / `plant-repo` are the repository's configurations byte
/// for byte (selector 2: gateway on disk, 3: plant on disk), so the corpus always holds inputs that
/// load and mutations reach the validated-config assertions; update them with the config files.
#[test]
fn the_repository_config_seeds_are_the_repository_configs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for (seed, sel, file) in [
        ("gateway-repo", 2u8, "config/gateway.toml"),
        ("plant-repo", 3u8, "config/plant.toml"),
    ] {
        let mut want = vec![sel];
        want.extend(std::fs::read(root.join(file)).unwrap());
        let got = std::fs::read(root.join("fuzz/corpus/daemon_config").join(seed)).unwrap();
        assert!(
            got == want,
            "fuzz/corpus/daemon_config/{seed} is not {file}: copy it again"
        );
    }
}

/// Every registered target has a test above, a cargo-fuzz binary and a corpus.
#[test]
fn every_target_is_wired() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let known = [
        "candump_line",
        "dbc_parse",
        "frame_decode",
        "j1939_id",
        "params_toml",
        "daemon_config",
        "log_asc",
        "log_blf",
        "log_mf4",
    ];
    for (name, _) in TARGETS {
        assert!(
            known.contains(name),
            "{name} has no test in tests/fuzz_stable.rs"
        );
        let bin = root.join("fuzz/fuzz_targets").join(format!("{name}.rs"));
        let src =
            std::fs::read_to_string(&bin).unwrap_or_else(|e| panic!("{}: {e}", bin.display()));
        assert!(
            src.contains(&format!("dogsync_fuzz_targets::{name}(")),
            "{} does not call dogsync_fuzz_targets::{name}",
            bin.display()
        );
        assert!(!corpus(name).is_empty());
    }
    assert_eq!(TARGETS.len(), known.len());
}
