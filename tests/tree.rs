//! `scripts/check-tree.sh`, the repository's weight rules that CI runs:
//! it passes on this tree, and refuses a tracked file over 5 MB outside
//! `models/`, a checkpoint of more than one epoch, and the checkpoint of a
//! finished training, each in a git tree made for the purpose. And
//! `docs/crate-graph.md` is the graph `scripts/crate-graph.py` draws of the
//! workspace as it is, and no crate has a module cycle.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

fn script() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check-tree.sh")
}

fn check(tree: &Path) -> Output {
    Command::new(script()).arg(tree).output().expect("run scripts/check-tree.sh")
}

/// `python3 scripts/NAME ARGS`.
fn python_script(name: &str, args: &[&std::ffi::OsStr]) -> (std::path::PathBuf, Output) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts").join(name);
    let run = Command::new("python3").arg(&script).args(args).output().expect("run python3");
    (script, run)
}

/// [`python_script`] with no arguments, which must pass on this tree.
fn passes(name: &str) -> std::path::PathBuf {
    let (script, run) = python_script(name, &[]);
    assert!(run.status.success(), "{name}: {}", String::from_utf8_lossy(&run.stderr));
    script
}

fn git(tree: &Path, args: &[&str]) {
    let status = Command::new("git").arg("-C").arg(tree).args(args).status().expect("run git");
    assert!(status.success(), "git {args:?}");
}

/// Tracked files: (path, size in bytes).
type Files<'a> = &'a [(&'a str, usize)];

/// A fresh git repository at `tree` tracking `files`.
fn tree_with(tree: &Path, files: Files) {
    let _ = std::fs::remove_dir_all(tree);
    std::fs::create_dir_all(tree).unwrap();
    git(tree, &["init", "-q"]);
    for (path, size) in files {
        let path = tree.join(path);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, vec![b'x'; *size]).unwrap();
    }
    git(tree, &["add", "-A"]);
}

#[test]
fn this_tree_keeps_the_weight_rules() {
    let run = check(Path::new(env!("CARGO_MANIFEST_DIR")));
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

#[test]
fn the_drawn_crate_graph_is_the_workspace_s() {
    let (_, run) = python_script("crate-graph.py", &["--check".as_ref()]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

#[test]
fn no_crate_has_a_module_cycle_and_the_check_would_see_one() {
    passes("check-module-cycles.py");
    // A crate whose `a` names `b` and `b` names `a` back (a doc comment naming
    // `c` is no use of it).
    let dir = std::env::temp_dir().join(format!("conemap-cycles-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("src")).unwrap();
    std::fs::write(dir.join("Cargo.toml"), "[package]\nname = \"x\"\n").unwrap();
    std::fs::write(dir.join("src/a.rs"), "use crate::b::B;\n/// see [`crate::c`]\npub struct A;\n").unwrap();
    std::fs::write(dir.join("src/b.rs"), "pub struct B(crate::a::A);\n").unwrap();
    std::fs::write(dir.join("src/c.rs"), "use crate::{a, b};\n").unwrap();
    let (_, run) = python_script("check-module-cycles.py", &["--root".as_ref(), dir.as_os_str()]);
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(!run.status.success(), "the cycle a <-> b went unseen");
    assert!(stderr.contains("module cycle in .: a , b (a -> b, b -> a)"), "{stderr}");
}

#[test]
fn no_library_names_anyhow_in_more_public_signatures_than_allowed() {
    let script = passes("check-anyhow.py");
    // A tree whose `formats` gains one: refused, naming the function; a trait's method and
    // a public field count too, comments and test modules do not.
    let root = std::env::temp_dir().join(format!("conemap-anyhow-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("formats/src")).unwrap();
    std::fs::create_dir_all(root.join("scripts")).unwrap();
    let lib = "// pub fn in_a_comment() -> anyhow::Result<()>\n\
               pub fn typed() -> Result<(), std::io::Error> { Ok(()) }\n\
               pub fn untyped(\n    x: u8,\n) -> anyhow::Result<u8> { Ok(x) }\n\
               pub trait Step { fn step(&mut self) -> anyhow::Result<()>; }\n\
               pub struct Held { pub why: anyhow::Error }\n\
               #[cfg(test)]\nmod tests { pub fn helper() -> anyhow::Result<()> { Ok(()) } }\n";
    std::fs::write(root.join("formats/src/lib.rs"), lib).unwrap();
    let check =
        |extra: &[&str]| Command::new("python3").arg(&script).args(["--root"]).arg(&root).args(extra).output().unwrap();
    let listed = String::from_utf8_lossy(&check(&["--list"]).stdout).into_owned();
    assert_eq!(listed.lines().count(), 3, "{listed}");
    assert!(listed.contains("fn untyped") && listed.contains("fn step") && listed.contains("pub why"), "{listed}");
    let refused = check(&[]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("formats has 3 public signatures naming anyhow, 0 allowed"), "{stderr}");
    std::fs::write(root.join("scripts/anyhow-allowed.txt"), "formats 3\n").unwrap();
    assert!(check(&[]).status.success(), "at its allowed count");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_heavy_file_or_a_checkpoint_left_behind_is_refused() {
    let root = std::env::temp_dir().join(format!("conemap-tree-{}", std::process::id()));
    let ok: Files = &[
        ("models/big/model.safetensors", 6_000_000),
        ("runs/a/model.safetensors", 1000),
        ("runs/b/checkpoint/net-3.bpk", 100),
        ("runs/b/checkpoint/optimizer-3.bpk", 100),
        ("runs/b/checkpoint/best-iou-2.bpk", 100),
        ("runs/b/checkpoint/progress.json", 10),
        ("docs/report.json", 5_000_000),
    ];
    tree_with(&root.join("ok"), ok);
    let run = check(&root.join("ok"));
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));

    let cases: [(&str, Files, &str); 3] = [
        ("heavy", &[("docs/report.json", 5_000_001)], "docs/report.json is 5000001 bytes"),
        (
            "epochs",
            &[("runs/b/checkpoint/net-3.bpk", 100), ("runs/b/checkpoint/net-4.bpk", 100)],
            "runs/b/checkpoint holds 2 net checkpoints",
        ),
        (
            "finished",
            &[("runs/a/model.safetensors", 100), ("runs/a/checkpoint/net-3.bpk", 100)],
            "runs/a/checkpoint is the checkpoint of a finished training",
        ),
    ];
    for (name, files, says) in cases {
        let tree = root.join(name);
        tree_with(&tree, &[ok, files].concat());
        let run = check(&tree);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(1), "{name}: {stderr}");
        assert!(stderr.contains(says), "{name}: expected `{says}` in {stderr}");
    }
    std::fs::remove_dir_all(&root).unwrap();
}
