#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! The command line as a user meets it: JSON shape, exit codes, errors
//! naming the file and line, plots on disk.

use std::path::Path;
use std::process::{Command, Output};

fn abs_hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_abs-hil")).args(args).output().expect("run abs-hil")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn sim_json_is_one_object_with_the_documented_keys() {
    let o = abs_hil(&["sim", "--scenario", "wet-jennite", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.trim().lines().count(), 1, "exactly one line of JSON");
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    for key in [
        "scenario",
        "controller",
        "initial_speed_mps",
        "stop_time_s",
        "stopping_distance_m",
        "ideal_stopping_distance_m",
        "stopping_distance_ratio",
        "adhesion_utilisation",
        "max_slip",
        "lock_time_s",
        "abs_active_time_s",
        "slip_rms_error",
        "frames_sent",
        "frames_received",
        "frames_rejected",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(v["scenario"], "wet-jennite");
    assert_eq!(v["controller"], "smc");
    assert_eq!(v["max_slip"].as_array().unwrap().len(), 4);
    assert!(v["stopping_distance_ratio"].as_f64().unwrap() <= 1.10);
    assert!(v["adhesion_utilisation"].as_f64().unwrap() >= 0.90);

    let none = abs_hil(&["sim", "--scenario", "wet-jennite", "--json", "--controller", "none"]);
    let v: serde_json::Value = serde_json::from_slice(&none.stdout).unwrap();
    assert!(v["max_slip"][0].as_f64().unwrap() >= 0.7 && v["max_slip"][1].as_f64().unwrap() >= 0.7);
}

#[test]
fn text_report_shows_wall_time_and_real_time_factor() {
    let o = abs_hil(&["sim"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("real-time factor") && text.contains("runs/s"), "{text}");
    assert!(text.contains("wet-jennite"));
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn a_bad_scenario_file_exits_2_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "bad.toml", "initial_speed_kph = 80.0\n\n[[road]]\nfrom_m = 0.0\nsurface = \"lava\"\n");
    let o = abs_hil(&["sim", "--scenario", &f]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains(&format!("{f}:5:")), "{e}");
    assert!(e.contains("unknown surface 'lava'"), "{e}");

    let syntax = write(dir.path(), "syntax.toml", "initial_speed_kph = 80.0\n[[road]\n");
    let o = abs_hil(&["sim", "--scenario", &syntax]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(&format!("{syntax}:2:")), "{}", stderr(&o));
}

#[test]
fn the_shipped_example_scenario_runs_a_split_stop() {
    let f = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/examples/my-stop.toml");
    let o = abs_hil(&["sim", "--scenario", f, "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["scenario"], "my-stop");
    assert_eq!(v["stopped"], true);
    assert!(v["lock_time_s"].as_array().unwrap().iter().all(|t| t.as_f64().unwrap() <= 0.1), "{v}");
}

#[test]
fn unknown_scenario_name_exits_2_and_lists_the_built_ins() {
    let o = abs_hil(&["sim", "--scenario", "moon-dust"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("wet-jennite"), "{}", stderr(&o));
}

#[test]
fn printed_defaults_load_back_and_a_bad_config_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let o = abs_hil(&["config"]);
    assert!(o.status.success());
    let f = write(dir.path(), "defaults.toml", &String::from_utf8(o.stdout).unwrap());
    let a = abs_hil(&["sim", "--json", "--config", &f]);
    let b = abs_hil(&["sim", "--json"]);
    let dist =
        |o: &Output| serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()["stopping_distance_m"].clone();
    assert_eq!(dist(&a), dist(&b), "the printed defaults are the defaults");

    let bad = write(dir.path(), "bad.toml", "[vehicle]\nmass_kg = 2337.0\nwheel_radius_m = -0.3\n");
    let o = abs_hil(&["sim", "--config", &bad]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(&format!("{bad}:3:")), "{}", stderr(&o));
    let typo = write(dir.path(), "typo.toml", "[vehicle]\nmass_kgg = 2337.0\n");
    let o = abs_hil(&["sim", "--config", &typo]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(&format!("{typo}:2:")), "{}", stderr(&o));
}

#[test]
fn plot_writes_the_papers_figures_with_labelled_axes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("figs");
    let o = abs_hil(&["sim", "--plot", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    for (file, label) in [
        ("wheel_speeds.svg", "km/h"),
        ("slip.svg", "slip"),
        ("vehicle_speed.svg", "estimated"),
        ("torque_command.svg", "N m"),
        ("ecb_current.svg", "(A)"),
        ("wheel_torque.svg", "N m"),
    ] {
        let svg = std::fs::read_to_string(out.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(svg.contains("time (s)") && svg.contains(label), "{file} lacks its axis labels");
        assert!(svg.matches("<polyline").count() >= 2, "{file} has no curves");
    }
}
