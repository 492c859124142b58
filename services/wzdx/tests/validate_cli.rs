//! The `wzdx-validate` binary: exit codes and messages.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

fn run(args: &[&std::ffi::OsStr]) -> (i32, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_wzdx-validate")).args(args).output().unwrap();
    (output.status.code().unwrap(), String::from_utf8(output.stdout).unwrap())
}

#[test]
fn exit_status_says_whether_every_file_is_valid() {
    let dir = std::env::temp_dir().join(format!("wzdx-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A feed as the mapper writes it: one cone.
    let golden = dir.join("four_cones.json");
    let settings = wzdx::FeedSettings {
        publisher: "conemap test".into(),
        data_source_id: "0d4f9a52-6c1e-4e7b-9a55-3f0c2b8d7e61".into(),
        organization_name: "conemap".into(),
        road_names: vec!["I-5".into()],
    };
    let cone = wzdx::Cone { anchor_id: 100, lat_deg: 47.6062, lon_deg: -122.3321, std_m: Some(0.05) };
    let feed = wzdx::device_feed(&settings, &[cone], 1_709_210_096_789_000_000);
    std::fs::write(&golden, wzdx::to_json_bytes(&feed).unwrap()).unwrap();
    let broken = dir.join("broken.json");
    std::fs::write(&broken, r#"{"type": "FeatureCollection", "features": []}"#).unwrap();
    let missing = dir.join("missing.json");

    let (code, stdout) = run(&[golden.as_os_str()]);
    assert_eq!(code, 0, "{stdout}");
    assert!(stdout.contains("four_cones.json: valid"), "{stdout}");

    let (code, stdout) = run(&[golden.as_os_str(), broken.as_os_str(), missing.as_os_str()]);
    assert_eq!(code, 1, "{stdout}");
    assert!(stdout.contains("broken.json: (root): \"feed_info\" is a required property"), "{stdout}");
    assert!(stdout.contains("missing.json: reading"), "{stdout}");

    let (code, _) = run(&[]);
    assert_eq!(code, 2);
    std::fs::remove_dir_all(&dir).unwrap();
}
