#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test
//! Issue 7's claims on the reduced matrix, as `abs-hil compare --set
//! reduced` prints them (the CI run of the league). The full matrix is in
//! docs/RESULTS.md. Claims that do not hold yet (issue 7, open) are named
//! where they are left out: the ice/dry washboard's locks, and
//! `smc-adaptive`'s 1.03 of the ideal on dry cobblestone (it beats `smc`
//! there but is not yet within it).

use std::collections::HashMap;
use std::process::Command;

fn reduced() -> HashMap<(String, String), serde_json::Value> {
    let o = Command::new(env!("CARGO_BIN_EXE_abs-hil"))
        .args(["compare", "--set", "reduced", "--json"])
        .output()
        .expect("run abs-hil");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| ((r["case"].as_str().unwrap().to_string(), r["controller"].as_str().unwrap().to_string()), r.clone()))
        .collect()
}

fn num(r: &serde_json::Value, key: &str) -> f64 {
    r[key].as_f64().unwrap_or(0.0)
}

#[test]
fn the_league_claims_hold_on_the_reduced_matrix() {
    let rows = reduced();
    let cases: Vec<String> = abs_hil::matrix::REDUCED.iter().map(|s| s.to_string()).collect();
    for ((case, controller), r) in &rows {
        // The ideal is a bound nothing beats.
        assert!(num(r, "ratio") >= 0.995, "{case} {controller}: ratio {}", num(r, "ratio"));
        assert!(num(r, "adhesion_utilisation") <= 1.005, "{case} {controller}: eps {}", num(r, "adhesion_utilisation"));
        // Nor the bound with the coils' fastest rise, which is above the ideal.
        let rise = num(r, "coil_rise_ratio");
        assert!(
            rise >= 1.0 && num(r, "ratio") >= 0.995 * rise,
            "{case} {controller}: ratio {} rise bound {rise}",
            num(r, "ratio")
        );
    }
    for case in &cases {
        let smc = &rows[&(case.clone(), "smc".to_string())];
        let sign = &rows[&(case.clone(), "smc-sign".to_string())];
        let adaptive = &rows[&(case.clone(), "smc-adaptive".to_string())];
        if !case.starts_with("pedal30") {
            // The adaptive target lets no brake go without cause either.
            let release = num(adaptive, "longest_release_s");
            assert!(release <= 0.15, "{case}: smc-adaptive release {release}");
        }
        if !case.starts_with("pedal30") && !case.starts_with("robust") {
            // Seeking the peak never costs more than 1 % against the fixed target.
            let (a, s) = (num(adaptive, "ratio"), num(smc, "ratio"));
            assert!(a <= s * 1.01, "{case}: smc-adaptive {a} smc {s}");
            if case == "dry-cobblestone-100" || case == "snow-50" {
                // Where the peak is far from 0.2 (0.40, 0.06), it finds it.
                assert!(a < s, "{case}: smc-adaptive {a} does not beat smc {s}");
            }
        }
        if case.starts_with("pedal30") {
            // A light pedal with three times the noise never triggers ABS.
            assert_eq!(num(smc, "abs_active_s"), 0.0, "{case}: ABS on a 30 % pedal");
            continue;
        }
        // No brake is let go without cause for longer than 0.15 s.
        assert!(num(smc, "longest_release_s") <= 0.15, "{case}: release {}", num(smc, "longest_release_s"));
        if case.starts_with("robust") {
            // Within 1.06 of the ideal and no lock, whatever the model error.
            assert!(num(smc, "ratio") <= 1.06, "{case}: ratio {}", num(smc, "ratio"));
            assert_eq!(num(smc, "lock_time_s"), 0.0, "{case}: locked");
        } else if !case.starts_with("ice-30") {
            // No longer than the peers people already use (at 50 km/h
            // and above; ice-30 is the one case at 30).
            for peer in ["bang-bang", "rule-based"] {
                let p = num(&rows[&(case.clone(), peer.to_string())], "ratio");
                for (name, r) in [("smc", smc), ("smc-adaptive", adaptive)] {
                    assert!(num(r, "ratio") <= p, "{case}: {name} {} {peer} {p}", num(r, "ratio"));
                }
            }
        }
        if !case.starts_with("robust") && !case.starts_with("washboard-ice") {
            // (The ice/dry washboards still lock: issue 7, open.)
            assert!(num(smc, "lock_time_s") <= 0.1, "{case}: lock {}", num(smc, "lock_time_s"));
            let none = &rows[&(case.clone(), "none".to_string())];
            if !case.starts_with("ice-30") && !case.contains("dry-cobblestone") {
                // (Ice at 30 km/h and dry cobblestone, whose optimum is a
                // locked wheel or slip 0.4: issue 7, open.)
                assert!(
                    num(smc, "ratio") <= num(none, "ratio") * 1.005,
                    "{case}: smc {} none {}",
                    num(smc, "ratio"),
                    num(none, "ratio")
                );
            }
        }
        let single = abs_hil::plant::tire::SURFACES.iter().any(|s| {
            case.strip_prefix(s.name).and_then(|rest| rest.strip_prefix('-')).is_some_and(|k| k.parse::<u32>().is_ok())
        });
        if single {
            let kph: u32 = case.rsplit('-').next().and_then(|k| k.parse().ok()).unwrap_or(0);
            if kph >= 50 && !case.starts_with("dry-cobblestone") {
                // Within 1.03 of the ideal (dry cobblestone not yet: issue 7, open).
                assert!(num(adaptive, "ratio") <= 1.03, "{case}: smc-adaptive {}", num(adaptive, "ratio"));
            }
            // SAT chatters less than sign().
            assert!(
                num(smc, "duty_chatter_per_s") < num(sign, "duty_chatter_per_s"),
                "{case}: chatter smc {} sign {}",
                num(smc, "duty_chatter_per_s"),
                num(sign, "duty_chatter_per_s")
            );
        }
    }
}
