#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers: a failed unwrap is a failed test
//! Hostile input, as a hostile user found it: values that panicked, hung or
//! gave a wrong answer, files that are not files, output that cannot be
//! written. Every case ends with a message and a non-zero exit (2 for bad
//! input, 1 for output), within a 10 s watchdog that kills a hung child.

use abs_hil::config::{Config, ConfigError};
use abs_hil::input::InputError;
use abs_hil::scenario::{Scenario, ScenarioError};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// Against a hang only: a child still running after this is killed and
/// the test fails. Not a timing requirement.
const WATCHDOG: Duration = Duration::from_secs(10);

fn abs_hil(args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_abs-hil"));
    cmd.args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    cmd
}

/// Runs `cmd` to its end, or kills it after [`WATCHDOG`] and fails.
fn run(mut cmd: Command) -> Output {
    let child = cmd.spawn().expect("spawn abs-hil");
    let pid = child.id();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(WATCHDOG) {
        Ok(out) => out.expect("wait for abs-hil"),
        Err(_) => {
            // The child is not reaped until the waiting thread returns, so
            // the pid is still the child's.
            let _ = Command::new("kill").args(["-KILL", &pid.to_string()]).status();
            panic!("{cmd:?} still running after {WATCHDOG:?}: killed");
        }
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit code `code`, a message containing every one of `needles`, no panic.
fn assert_fails(o: &Output, code: i32, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr: {e}");
    assert!(!e.contains("panicked"), "a panic: {e}");
    for n in needles {
        assert!(e.contains(n), "{n:?} not in: {e}");
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

// ---- panics -------------------------------------------------------------

#[test]
fn float_flags_out_of_range_exit_2_without_a_panic() {
    for v in ["inf", "1e30", "nan", "-1", "3601"] {
        let o = run(abs_hil(&["plant", "--iface", "vcan-none", &format!("--wait-s={v}")]));
        assert_fails(&o, 2, &["--wait-s", "[0, 3600] s"]);
    }
    for v in ["inf", "0", "nan"] {
        let o = run(abs_hil(&["rt-bench", &format!("--seconds={v}")]));
        assert_fails(&o, 2, &["--seconds", "(0, 3600] s"]);
    }
    let o = run(abs_hil(&["sim", "--bus-latency-ms", "18446744073709551615"]));
    assert_fails(&o, 2, &["--bus-latency-ms"]);
    for v in ["-1", "100001", "1e3"] {
        let o = run(abs_hil(&["rt-bench", "--seconds=1", &format!("--cpu-dma-latency-us={v}")]));
        assert_fails(&o, 2, &["--cpu-dma-latency-us"]);
    }
}

#[test]
fn a_full_disk_on_stdout_is_an_error_not_a_panic() {
    for args in
        [&["config"][..], &["can-spec"], &["scenarios"], &["sim", "--json"], &["sim"], &["--help"], &["--version"]]
    {
        let mut cmd = abs_hil(args);
        cmd.stdout(std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap());
        let o = run(cmd);
        assert_fails(&o, 1, &["cannot write to standard output"]);
    }
}

#[test]
fn a_closed_pipe_on_stdout_is_an_error_not_a_panic() {
    for args in [&["sim"][..], &["sim", "--json"], &["config"], &["can-spec"]] {
        // The reading end is closed before the child starts: its first
        // write meets a broken pipe, as `sim | head -c 10` can.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let mut cmd = abs_hil(args);
        cmd.stdout(writer);
        let o = run(cmd);
        assert_fails(&o, 1, &["cannot write to standard output"]);
        assert_eq!(stderr(&o).lines().count(), 1, "one short line: {}", stderr(&o));
    }
}

// ---- hangs --------------------------------------------------------------

/// The values that hung `sim`, `results` and `rt-bench` in the tone-wheel
/// loop: each must end at load with exit 2, naming its line and range.
const HANGING_CONFIG: &[(&str, &str, &str)] = &[
    ("vehicle", "wheel_radius_m = 1e-9", "[0.1, 1] m"),
    ("vehicle", "wheel_radius_m = 1e9", "[0.1, 1] m"),
    ("vehicle", "front_wheel_inertia_kgm2 = 1e-9", "[0.1, 50] kg m^2"),
    ("vehicle", "rear_wheel_inertia_kgm2 = 1e-9", "[0.1, 50] kg m^2"),
    ("vehicle", "mass_kg = 1e300", "[500, 20000] kg"),
    ("vehicle", "air_density_kgpm3 = -100", "[0, 2] kg/m^3"),
    ("sensors", "tone_wheel_teeth = 4294967295", "[1, 1000] teeth"),
];

#[test]
fn config_values_that_hung_exit_2_at_load() {
    let dir = tempfile::tempdir().unwrap();
    for (i, (section, line, range)) in HANGING_CONFIG.iter().enumerate() {
        let f = write(dir.path(), &format!("h{i}.toml"), &format!("# hostile\n[{section}]\n{line}\n"));
        let at = format!("{}:3:", s(&f));
        for cmd in ["sim", "results"] {
            let o = run(abs_hil(&[cmd, "--config", s(&f)]));
            assert_fails(&o, 2, &[&at, range]);
        }
    }
}

#[test]
fn a_burckhardt_that_hung_exits_2_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let f = write(dir.path(), "b.toml", "initial_speed_kph = 100\n[[road]]\nfrom_m = 0\nburckhardt = [1e10, 20, 0]\n");
    let at = format!("{}:4:", s(&f));
    for args in [&["sim", "--scenario", s(&f)][..], &["rt-bench", "--seconds", "1", "--scenario", s(&f)]] {
        let o = run(abs_hil(args));
        assert_fails(&o, 2, &[&at, "burckhardt[0] = 1e10", "(0, 3]"]);
    }
}

#[test]
fn a_fifo_is_refused_without_waiting_for_a_writer() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo.toml");
    let made = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(made.success());
    for flag in ["--scenario", "--config"] {
        let o = run(abs_hil(&["sim", flag, s(&fifo)]));
        assert_fails(&o, 2, &[s(&fifo), "a FIFO, not a regular file"]);
    }
}

#[test]
fn dev_zero_and_huge_files_are_refused_without_reading_them_whole() {
    for flag in ["--scenario", "--config"] {
        let o = run(abs_hil(&["sim", flag, "/dev/zero"]));
        assert_fails(&o, 2, &["/dev/zero: a character device, not a regular file"]);
    }
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.toml");
    std::fs::File::create(&big).unwrap().set_len(2 << 20).unwrap();
    for flag in ["--scenario", "--config"] {
        let o = run(abs_hil(&["sim", flag, s(&big)]));
        assert_fails(&o, 2, &[s(&big), "larger than the 1048576-byte limit"]);
    }
    let o = run(abs_hil(&["sim", "--config", s(dir.path())]));
    assert_fails(&o, 2, &["a directory, not a regular file"]);
}

// ---- wrong results from bad input ---------------------------------------

#[test]
fn arrays_of_the_wrong_length_are_errors_at_their_line() {
    let dir = tempfile::tempdir().unwrap();
    let road = "initial_speed_kph = 100\n[[road]]\nfrom_m = 0\nburckhardt = [0.5, 20, 0.2, 9]\n";
    let f = write(dir.path(), "b4.toml", road);
    let o = run(abs_hil(&["sim", "--scenario", s(&f)]));
    assert_fails(&o, 2, &[&format!("{}:4:", s(&f)), "burckhardt must have exactly 3 elements, has 4"]);

    let pedal = "initial_speed_kph = 100\n[pedal]\npoints = [[0.0, 0.0],\n  [0.2, 1.0, 7.0]]\n[[road]]\nfrom_m = 0\nsurface = \"snow\"\n";
    let f = write(dir.path(), "p3.toml", pedal);
    let o = run(abs_hil(&["sim", "--scenario", s(&f)]));
    assert_fails(&o, 2, &[&format!("{}:4:", s(&f)), "points[1] must have exactly 2 elements, has 3"]);

    let map = Config::default().to_toml().replacen("-47.", "1.0,\n    -47.", 1);
    let f = write(dir.path(), "m.toml", &map);
    let row = map.lines().position(|l| l.trim() == "1.0,").unwrap();
    let o = run(abs_hil(&["sim", "--config", s(&f)]));
    assert_fails(&o, 2, &[&format!("{}:{row}:", s(&f)), "a[0] must have exactly 3 elements, has 4"]);
}

#[test]
fn nan_and_inf_are_errors_not_a_zero_metre_stop() {
    let dir = tempfile::tempdir().unwrap();
    for (line, range) in [("rolling_resistance = nan", "[0, 0.1]"), ("drag_area_m2 = inf", "[0, 10] m^2")] {
        let f = write(dir.path(), "n.toml", &format!("[vehicle]\n{line}\n"));
        let o = run(abs_hil(&["sim", "--json", "--config", s(&f)]));
        assert_fails(&o, 2, &[&format!("{}:2:", s(&f)), "is not a finite number", range]);
        assert!(o.stdout.is_empty(), "no report of a stop");
    }
    let f = write(dir.path(), "s.toml", "initial_speed_kph = nan\n[[road]]\nfrom_m = 0\nsurface = \"ice\"\n");
    let o = run(abs_hil(&["sim", "--json", "--scenario", s(&f)]));
    assert_fails(&o, 2, &[&format!("{}:1:", s(&f)), "not a finite number"]);
}

/// Every value in `abs-hil config`'s own output, each element of the
/// torque map's multi-line rows included: its 1-based line, the text
/// before it and the text after it on that line.
fn value_lines(text: &str) -> Vec<(usize, String, String)> {
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if let Some((key, v)) = l.split_once(" = ") {
            if v != "[" {
                out.push((i + 1, format!("{key} = "), String::new()));
            }
        } else if t.ends_with(',') && t != "[" && t != "]," {
            let indent = &l[..l.len() - l.trim_start().len()];
            out.push((i + 1, indent.to_string(), ",".to_string()));
        }
    }
    out
}

fn error_line(text: &str) -> (usize, String) {
    match Config::parse(text, Path::new("c.toml")) {
        Err(ConfigError::Invalid { line, message, .. }) => (line, message),
        other => panic!("expected an error, got {other:?}\n{text}"),
    }
}

#[test]
fn every_key_of_the_printed_config_is_reported_at_its_own_line() {
    let o = run(abs_hil(&["config"]));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let values = value_lines(&text);
    assert!(values.len() >= 57 + 9, "every key and the 9 map coefficients: {}", values.len());
    for (line, before, after) in &values {
        for bad in ["\"x\"", "nan", "-inf", "1e12", "-1e12"] {
            let mut corrupt = lines.clone();
            let replaced = format!("{before}{bad}{after}");
            corrupt[line - 1] = &replaced;
            let (got, message) = error_line(&(corrupt.join("\n") + "\n"));
            assert_eq!(got, *line, "{} -> {replaced} reported at line {got}: {message}", lines[line - 1]);
        }
    }
    // Each row of the torque map with a fourth element: the row's line.
    for (i, l) in lines.iter().enumerate().filter(|(_, l)| l.trim() == "[") {
        let mut corrupt = lines.clone();
        let longer = format!("{l} 0.0,");
        corrupt[i] = &longer;
        let (got, message) = error_line(&(corrupt.join("\n") + "\n"));
        assert_eq!(got, i + 1, "{message}");
        assert!(message.contains("must have exactly 3 elements, has 4"), "{message}");
    }
    // And through the binary, for one coefficient deep in the map.
    let line = lines.iter().position(|l| l.trim().starts_with("-0.00024")).unwrap() + 1;
    let dir = tempfile::tempdir().unwrap();
    let mut corrupt = lines.clone();
    corrupt[line - 1] = "    1e12,";
    let f = write(dir.path(), "c.toml", &(corrupt.join("\n") + "\n"));
    let o = run(abs_hil(&["sim", "--config", s(&f)]));
    assert_fails(&o, 2, &[&format!("{}:{line}:", s(&f)), "a[2][2] = 1e12 is out of range"]);
}

// ---- never a panic ------------------------------------------------------

/// The shipped example scenario: the seed of the mutations.
const SCENARIO: &str = include_str!("../docs/examples/my-stop.toml");

/// A parsed scenario's numbers are within the documented ranges.
fn assert_scenario_in_range(sc: &Scenario, text: &str) {
    let kph = sc.initial_speed_mps * 3.6;
    assert!(kph > 0.0 && kph <= 250.0 + 1e-9, "{kph}\n{text}");
    assert!(sc.max_time_s > 0.0 && sc.max_time_s <= 3600.0, "{}\n{text}", sc.max_time_s);
    for t in [0.0, 0.1, 0.3, 1.0, 100.0, 4000.0] {
        let p = sc.pedal.at(t);
        assert!((0.0..=1.0).contains(&p), "pedal {p} at {t}\n{text}");
    }
    for seg in sc.road.segments() {
        let b = seg.tire;
        assert!(seg.from_m.is_finite(), "{text}");
        assert!(b.c1 > 0.0 && b.c1 <= 3.0 && b.c2 > 0.0 && b.c2 <= 1000.0 && (0.0..=3.0).contains(&b.c3), "{text}");
    }
}

fn check_config(text: &str) {
    match Config::parse(text, Path::new("c.toml")) {
        Ok(cfg) => {
            assert_eq!(cfg.validate(), Ok(()), "accepted out of range:\n{text}");
            // Independently of the table, the values that hung or misled.
            let v = &cfg.vehicle;
            let within = |x: f64, lo: f64, hi: f64| x.is_finite() && (lo..=hi).contains(&x);
            assert!(within(v.mass_kg, 500.0, 20_000.0) && within(v.wheel_radius_m, 0.1, 1.0), "{text}");
            assert!(within(v.front_wheel_inertia_kgm2, 0.1, 50.0) && within(v.rear_wheel_inertia_kgm2, 0.1, 50.0));
            assert!(within(v.air_density_kgpm3, 0.0, 2.0) && within(v.rolling_resistance, 0.0, 0.1));
            assert!(within(v.drag_area_m2, 0.0, 10.0) && (1..=1000).contains(&cfg.sensors.tone_wheel_teeth));
        }
        Err(ConfigError::Invalid { line, .. }) => assert!(line >= 1 && line <= text.lines().count().max(1) + 1),
        Err(e) => panic!("{e}"),
    }
}

fn check_scenario(text: &str) {
    match Scenario::parse(text, Path::new("s.toml")) {
        Ok(sc) => assert_scenario_in_range(&sc, text),
        Err(ScenarioError::File(InputError::Invalid { line, .. })) => {
            assert!(line >= 1 && line <= text.lines().count().max(1) + 1)
        }
        Err(e) => panic!("{e}"),
    }
}

/// Values a mutation puts in place of a line's value.
fn hostile_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("1e308".to_string()),
        Just("0".to_string()),
        Just("\"x\"".to_string()),
        Just("[1.0, 2.0, 3.0, 4.0]".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        "[ -~]{0,12}",
    ]
}

/// A mutation of `text`: a line's value replaced, a line dropped,
/// duplicated or cut, or random text spliced in.
fn mutate(text: &str, line: usize, how: u8, value: &str, junk: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let i = line % lines.len();
    match how % 5 {
        0 => {
            if let Some((k, _)) = lines[i].split_once('=') {
                lines[i] = format!("{k}= {value}");
            } else {
                lines[i] = format!("{} {value}", lines[i]);
            }
        }
        1 => {
            lines.remove(i);
        }
        2 => {
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        3 => {
            let cut = lines[i].char_indices().nth(value.len() % (lines[i].len() + 1)).map_or(0, |c| c.0);
            lines[i].truncate(cut);
        }
        _ => lines.insert(i, junk.to_string()),
    }
    lines.join("\n") + "\n"
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let text = String::from_utf8_lossy(&bytes);
        check_config(&text);
        check_scenario(&text);
    }

    #[test]
    fn mutated_configs_are_accepted_in_range_or_refused(
        line in any::<usize>(), how in any::<u8>(), value in hostile_value(), junk in "[ -~\n]{0,40}",
    ) {
        check_config(&mutate(&Config::default().to_toml(), line, how, &value, &junk));
    }

    #[test]
    fn mutated_scenarios_are_accepted_in_range_or_refused(
        line in any::<usize>(), how in any::<u8>(), value in hostile_value(), junk in "[ -~\n]{0,40}",
    ) {
        check_scenario(&mutate(SCENARIO, line, how, &value, &junk));
    }
}
