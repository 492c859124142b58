//! `scripts/check-tree.sh`, the repository's weight rules that CI runs:
//! it passes on this tree, and refuses a tracked file over 5 MB outside
//! `models/`, a checkpoint of more than one epoch, and the checkpoint of a
//! finished training, each in a git tree made for the purpose. And
//! `docs/crate-graph.md` is the graph `scripts/crate-graph.py` draws of the
//! workspace as it is.

#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

fn script() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check-tree.sh")
}

fn check(tree: &Path) -> Output {
    Command::new(script()).arg(tree).output().expect("run scripts/check-tree.sh")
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
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/crate-graph.py");
    let run = Command::new("python3").arg(script).arg("--check").output().expect("run scripts/crate-graph.py");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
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
