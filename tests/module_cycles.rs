//! No import circle between the modules of any crate of the workspace (tools/module-cycles.py),
//! and the checker itself on small crates with and without a circle.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn checker(workspace: &Path) -> Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/module-cycles.py");
    Command::new("python3")
        .arg(&script)
        .arg(workspace)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 {}: {e}", script.display()))
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A throw-away crate under the target directory: `files` are (path under the crate, contents).
fn synthetic(name: &str, files: &[(&str, &str)]) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("module-cycles-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    for (path, contents) in files {
        let p = dir.join(path);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, contents).unwrap();
    }
    dir
}

#[test]
fn the_workspace_has_no_circle_between_modules() {
    let o = checker(Path::new(env!("CARGO_MANIFEST_DIR")));
    assert!(
        o.status.success(),
        "tools/module-cycles.py found circles:\n{}",
        text(&o)
    );
}

const MANIFEST: &str = "[package]\nname = \"tiny\"\nversion = \"0.0.0\"\n";

#[test]
fn a_circle_through_crate_and_super_paths_is_reported_with_its_imports() {
    let dir = synthetic(
        "circle",
        &[
            ("Cargo.toml", MANIFEST),
            (
                "src/lib.rs",
                "pub mod a;\npub mod b;\npub mod c;\npub use b::B;\n",
            ),
            (
                "src/a.rs",
                "//! Uses B.\nuse crate::{c::C, B};\npub struct A(pub B, pub C);\n",
            ),
            (
                "src/b.rs",
                "pub struct B;\npub fn make() -> super::a::A {\n    todo!()\n}\n",
            ),
            ("src/c.rs", "pub struct C;\n"),
            // a second circle one level down, in a folder module
            ("crates/inner/Cargo.toml", "[package]\nname = \"inner\"\n"),
            ("crates/inner/src/lib.rs", "pub mod net;\n"),
            ("crates/inner/src/net/mod.rs", "mod x;\nmod y;\n"),
            (
                "crates/inner/src/net/x.rs",
                "pub fn f() { super::y::g() }\n",
            ),
            (
                "crates/inner/src/net/y.rs",
                "pub fn g() {}\n#[cfg(test)]\nmod tests {\n    use crate::net::x::f;\n}\n",
            ),
        ],
    );
    let o = checker(&dir);
    let out = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}");
    assert!(
        out.contains("tiny (lib): circle between the modules of crate: a, b"),
        "{out}"
    );
    assert!(
        out.contains("a -> b   src/a.rs:2: use crate::{c::C, B};"),
        "{out}"
    );
    assert!(out.contains("b -> a   src/b.rs:2:"), "{out}");
    assert!(!out.contains("-> c"), "c is in no circle: {out}");
    assert!(
        out.contains("inner (lib): circle between the modules of crate::net: x, y"),
        "{out}"
    );
    assert!(
        out.contains("y -> x   crates/inner/src/net/y.rs:4:"),
        "{out}"
    );
    assert!(out.contains("2 circles"), "{out}");
}

#[test]
fn a_crate_without_circle_passes_whatever_its_comments_and_strings_say() {
    let dir = synthetic(
        "none",
        &[
            ("Cargo.toml", MANIFEST),
            ("src/lib.rs", "pub mod a;\npub mod b;\n"),
            ("src/a.rs", "use crate::b::B;\npub struct A(pub B);\n"),
            (
                "src/b.rs",
                "//! Not [`crate::a::A`]: that would be a circle.\npub struct B;\n\
                 pub const NOTE: &str = \"crate::a::A\";\n/* super::a */\n\
                 #[cfg(test)]\nmod tests {\n    use super::*;\n    use super::super::b::B as Same;\n}\n",
            ),
        ],
    );
    let o = checker(&dir);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("no circle in 1 crate"), "{}", text(&o));
}

#[test]
fn a_missing_module_file_is_an_error_naming_it() {
    let dir = synthetic(
        "missing",
        &[("Cargo.toml", MANIFEST), ("src/lib.rs", "pub mod gone;\n")],
    );
    let o = checker(&dir);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(text(&o).contains("`mod gone;` has no file"), "{}", text(&o));
}
