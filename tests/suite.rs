#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! `abs-hil suite`: verdicts, exit codes and the JUnit file. The JUnit
//! schema check is tests/interop/run_suite.sh (xmlschema, junitparser).

use std::process::Command;

fn suite(text: &str, extra: &[&str]) -> (i32, String, String, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("s.toml");
    std::fs::write(&p, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_abs-hil"))
        .arg("suite")
        .arg(&p)
        .args(extra)
        .current_dir(dir.path())
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        dir,
    )
}

#[test]
fn the_smoke_suite_passes_and_says_so_in_junit() {
    let dir = tempfile::tempdir().unwrap();
    let xml = dir.path().join("smoke.xml");
    let out = Command::new(env!("CARGO_BIN_EXE_abs-hil"))
        .args(["suite", "suites/smoke.toml", "--junit"])
        .arg(&xml)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stdout));
    let x = std::fs::read_to_string(&xml).unwrap();
    assert!(x.contains("<testsuite name=\"smoke\" tests=\"2\" failures=\"0\""), "{x}");
    assert!(!x.contains("<failure"), "{x}");
}

#[test]
fn a_case_without_abs_fails_with_its_criterion_and_value_and_exit_1() {
    let text = "[[case]]\nname = \"no ABS\"\nscenario = \"dry-asphalt-100\"\ncontroller = \"none\"\ncriteria = { max_lock_s = 0.1 }\n\
                [[case]]\nscenario = \"dry-asphalt\"\nspeed_kph = 40\ncriteria = { max_lock_s = 0.1, min_epsilon = 0.75 }\n";
    let (code, stdout, stderr, dir) = suite(text, &["--junit", "r.xml", "--out", "report"]);
    assert_eq!(code, 1, "{stdout}{stderr}");
    assert!(stderr.contains("2 of 2 cases failed"), "{stderr}");
    assert!(stdout.contains("FAIL  no ABS"), "{stdout}");
    let x = std::fs::read_to_string(dir.path().join("r.xml")).unwrap();
    // The locked wheels of `none`: the criterion, the value, the limit.
    let fail = x.split("<failure").nth(1).unwrap();
    assert!(fail.contains("message=\"max_lock_s = ") && fail.contains("&gt; maximum 0.1"), "{x}");
    let lock: f64 = fail.split("max_lock_s = ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(lock > 1.0, "no ABS locks for seconds: {lock}");
    // ε is not measured on a stop from 40 km/h: a failure that says so.
    assert!(x.contains("min_epsilon: not measured"), "{x}");
    // The report has the failed cases' plots.
    let md = std::fs::read_to_string(dir.path().join("report/report.md")).unwrap();
    assert!(md.contains("**fail**") && md.contains("case-000/slip.svg"), "{md}");
    assert!(dir.path().join("report/case-000").read_dir().unwrap().count() > 0);
}

#[test]
fn bad_suites_exit_2_naming_the_file_line_and_key() {
    let cases = [
        ("[[case]]\nscenario = \"dry-asphalt\"\nspeed_kph = 1e9\n", "s.toml:2: case[0].scenario", "speed_kph"),
        ("[[case]]\nscenario = \"dry-asphalt\"\nrepetitions = 0\n", "s.toml:3: case[0].repetitions", "1 to 100"),
        (
            "[[case]]\nscenario = \"dry-asphalt\"\ncriteria = { max_lock_s = nan }\n",
            "case[0].criteria.max_lock_s",
            "outside",
        ),
        ("[[case]]\nscenario = \"dry-asphalt\"\nspeed = 4\n", "s.toml:3", "unknown field"),
        ("[[case]]\nscenario = \"no-such-road\"\n", "case[0].scenario", "no-such-road"),
        ("name = \"empty\"\n", "case", "1 to 1000"),
        ("[[case]]\nscenario = \"dry-asphalt\"\ncontroller = \"pid\"\n", "s.toml:3", "unknown variant"),
    ];
    for (text, at, what) in cases {
        let (code, _, err, _dir) = suite(text, &[]);
        assert_eq!(code, 2, "{text}: {err}");
        assert!(err.contains(at) && err.contains(what), "{text}: wants {at:?} and {what:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn a_case_on_a_rig_profile_runs_on_its_frames_and_a_bad_profile_exits_2() {
    let example = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/examples/rig/brake_ecu.toml");
    // The same stop on our frames and on the example rig's (10 ms wheel
    // speeds): both pass, and the rig's stop is a different one.
    let text = format!(
        "[defaults]\ncriteria = {{ max_lock_s = 0.1, max_ratio = 1.1 }}\n\
         [[case]]\nname = \"ours\"\nscenario = \"wet-jennite\"\n\
         [[case]]\nname = \"example rig\"\nscenario = \"wet-jennite\"\nrig = \"{example}\"\n"
    );
    let (code, stdout, stderr, _dir) = suite(&text, &["--json"]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let ratio = |i: usize| v[i]["row"]["ratio"].as_f64().unwrap();
    assert!(ratio(0) != ratio(1), "the rig case ran on our frames: {stdout}");
    assert!((ratio(1) / ratio(0) - 1.0).abs() < 0.03, "{stdout}");
    // --rig applies to every case without its own.
    let (code, stdout2, stderr, _dir) = suite(&text, &["--json", "--rig", example]);
    assert_eq!(code, 0, "{stderr}");
    let w: serde_json::Value = serde_json::from_str(&stdout2).unwrap();
    assert_eq!(w[0]["row"]["ratio"], v[1]["row"]["ratio"], "--rig: {stdout2}");
    // A profile that does not exist: exit 2, naming the suite's key and line.
    let bad = text.replace(example, "missing.toml");
    let (code, _, stderr, _dir) = suite(&bad, &[]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("case[1].rig") && stderr.contains("s.toml:9"), "{stderr}");
}
