//! `octopusd check-config`: validates the files as start-up would, starts
//! nothing, prints the effective configuration; a bad file is exit 1 with
//! the file and key named.

use std::process::Command;

fn check(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_octopusd"))
        .arg("check-config")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn valid_files_pass_and_a_bad_key_is_named() {
    let dir = std::env::temp_dir().join(format!("octopusd-check-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let log_dir = dir.join("logs");
    // The shipped files are valid; nothing is created (no log directory).
    let o = check(&[
        "--config",
        root.join("config/octopus3.toml").to_str().unwrap(),
        "--gait",
        root.join("config/gait.toml").to_str().unwrap(),
        "--estimation",
        root.join("config/estimation.toml").to_str().unwrap(),
        "--scenario",
        "bricks-20cm",
        "--log-dir",
        log_dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["backend"]["scenario"], "bricks-20cm");
    assert_eq!(
        v["gait"],
        serde_json::to_value(octopusd::daemon::gait_config(None).unwrap()).unwrap()
    );
    assert!(!log_dir.exists(), "check-config created the log directory");
    // A gait file with an out-of-range value: exit 1, file and key named.
    let bad = dir.join("gait.toml");
    std::fs::write(&bad, "step_lift_m = -1.0\n").unwrap();
    let o = check(&["--gait", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("gait.toml") && err.contains("step_lift_m"),
        "{err}"
    );
    // An unknown key in a safety file.
    let bad = dir.join("safety.toml");
    std::fs::write(&bad, "no_such_key = 1.0\n").unwrap();
    let o = check(&["--safety", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("safety.toml") && err.contains("no_such_key"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
