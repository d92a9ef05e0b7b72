#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! The node summaries carry their CPU cost (issue 11, item 4): user and
//! system time per second of the run, of the real-time thread and of the
//! process, in text and JSON. Behaviour only: no figure is bounded.

use abs_hil::config::Config;
use abs_hil::hil::{self, NodeOptions, PlantStart};
use abs_hil::linux_can::SocketCanBus;
use abs_hil::output::Render;
use abs_hil::rt::RtOptions;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

const KEYS: [&str; 5] =
    ["wall_s", "thread_user_s_per_s", "thread_system_s_per_s", "process_user_s_per_s", "process_system_s_per_s"];

fn opts() -> NodeOptions {
    NodeOptions { iface: "nosuchcan6".into(), rt: RtOptions::default() }
}

/// A run asked to stop before it starts: one tick (the final frames), on a
/// link that is down (no CAN needed), so it ends at once.
fn stopped() -> Arc<AtomicBool> {
    Arc::new(AtomicBool::new(true))
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap()
}

fn assert_cpu(json: &serde_json::Value, text: &str) {
    let cpu = &json["cpu"];
    for k in KEYS {
        let v = cpu[k].as_f64().unwrap_or_else(|| panic!("no cpu.{k} in {json}"));
        assert!(v.is_finite() && v >= 0.0, "cpu.{k} = {v}");
    }
    assert!(text.contains("cpu ") && text.contains("ms/s user"), "{text}");
}

#[test]
fn the_controller_summary_carries_its_cpu_cost() {
    let bus = SocketCanBus::down("nosuchcan6", &[]);
    let s = runtime().block_on(hil::run_controller(&Config::default(), bus, &opts(), stopped())).unwrap();
    assert_cpu(&serde_json::to_value(&s).unwrap(), &s.text());
}

#[test]
fn the_plant_summary_carries_its_cpu_cost() {
    let sc = abs_hil::scenario::builtin("wet-jennite").unwrap();
    let bus = SocketCanBus::down("nosuchcan6", &[]);
    let start = PlantStart { wait_for_controller: None, seed: 1 };
    let run =
        runtime().block_on(hil::run_plant(&Config::default(), &sc, bus, &opts(), start, "smc", stopped())).unwrap();
    let json = serde_json::to_value(&run).unwrap();
    assert_cpu(&json["hil"]["plant"], &run.text());
}
