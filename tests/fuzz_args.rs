//! Fuzz targets as property tests (issue 10 item 5; docs/reliability.md):
//! the command-line values that take free text (`--wait-s`, `--seconds`,
//! `sweep --param`, `--controllers`, `--shard`) and the generated-block
//! replacement of `--update-doc`, which reads a document from outside.
//! Any text gives a value in its documented range or an error message,
//! never a panic.

use abs_hil::cli::{parse_run_seconds, parse_wait, MAX_FLAG_S};
use abs_hil::league::compare::Shard;
use abs_hil::league::sweep::Param;
use abs_hil::league::table::{markers, replace_block};
use abs_hil::league::ControllerList;
use proptest::prelude::*;

/// Free text, and text that looks like what the flag wants.
fn flag_text() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<String>(),
        "[ -~]{0,24}",
        any::<f64>().prop_map(|v| format!("{v:e}")),
        any::<f64>().prop_map(|v| format!(" {v} ")),
        prop::sample::select(vec!["inf", "-inf", "nan", "NaN", "1e30", "-0", "0x10", "3600.0000001", "", "1/0", "0/0"])
            .prop_map(String::from),
        "[0-9]{0,25}/[0-9]{0,25}",
        "[a-z_.]{0,20}=[-0-9.,a-z\"\\[\\]]{0,30}",
        "[a-z-]{0,12}(,[a-z-]{0,12}){0,4}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    #[test]
    fn seconds_flags_are_in_range_or_an_error(s in flag_text()) {
        match parse_wait(&s) {
            Ok(d) => prop_assert!(d.as_secs_f64() <= MAX_FLAG_S),
            Err(e) => prop_assert!(!e.is_empty()),
        }
        match parse_run_seconds(&s) {
            Ok(v) => prop_assert!(v.is_finite() && v > 0.0 && v <= MAX_FLAG_S),
            Err(e) => prop_assert!(!e.is_empty()),
        }
    }

    #[test]
    fn list_flags_are_well_formed_or_an_error(s in flag_text()) {
        if let Ok(p) = Param::parse(&s) {
            prop_assert!(!p.key.is_empty() && !p.values.is_empty());
        }
        if let Ok(shard) = Shard::parse(&s) {
            prop_assert!(shard.index < shard.count);
        }
        if let Ok(list) = ControllerList::parse(&s) {
            prop_assert!(!list.0.is_empty());
        }
    }

    /// A document with the markers anywhere (or missing, repeated, in the
    /// wrong order): the block goes between them, or the answer is None.
    #[test]
    fn update_doc_replaces_between_the_markers_or_refuses(
        pieces in prop::collection::vec((any::<String>(), 0u8..4), 0..6), block in "[ -~\n]{0,40}",
    ) {
        let command = "abs-hil compare --set reduced";
        let (begin, end) = markers(command);
        let mut doc = String::new();
        for (text, marker) in &pieces {
            doc.push_str(text);
            match marker {
                1 => doc.push_str(&begin),
                2 => doc.push_str(&end),
                _ => {}
            }
        }
        if let Some(new) = replace_block(&doc, command, &block) {
            let i = new.find(&begin).map(|i| i + begin.len());
            prop_assert!(i.is_some_and(|i| new[i..].starts_with(&block)), "{new:?}");
        } else {
            prop_assert!(!doc.contains(&begin) || !doc[doc.find(&begin).unwrap_or(0)..].contains(&end));
        }
    }
}
