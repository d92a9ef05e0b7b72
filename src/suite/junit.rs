//! JUnit XML of a suite's verdicts: the structure common CI systems read
//! (Jenkins, GitLab, GitHub test reporters): `testsuites` > `testsuite` >
//! `testcase`, a failed case with one `failure` whose message names the
//! failed criterion and the measured value.

use super::Verdict;
use std::fmt::Write as _;

/// `text` with the five XML special characters escaped, and control
/// characters that XML 1.0 cannot carry dropped.
pub fn escape(text: &str) -> String {
    let mut o = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            '\t' | '\n' | '\r' => o.push(ch),
            c if (c as u32) < 0x20 => {}
            c => o.push(c),
        }
    }
    o
}

/// The JUnit XML document of a suite run; `timestamp` is ISO 8601.
pub fn document(suite: &str, verdicts: &[Verdict], wall_s: f64, timestamp: &str) -> String {
    let failed = verdicts.iter().filter(|v| !v.passed).count();
    let mut o = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        o,
        "<testsuites name=\"abs-hil\" tests=\"{}\" failures=\"{failed}\" errors=\"0\" time=\"{wall_s:.3}\">",
        verdicts.len()
    );
    let name = escape(suite);
    let _ = writeln!(
        o,
        "  <testsuite name=\"{name}\" tests=\"{}\" failures=\"{failed}\" errors=\"0\" skipped=\"0\" time=\"{wall_s:.3}\" timestamp=\"{}\">",
        verdicts.len(),
        escape(timestamp)
    );
    for v in verdicts {
        let _ = write!(
            o,
            "    <testcase classname=\"{name}.{}\" name=\"{}\" time=\"{:.3}\"",
            escape(&v.controller),
            escape(&v.name),
            v.wall_s
        );
        if v.passed {
            o.push_str("/>\n");
            continue;
        }
        o.push_str(">\n");
        let message: Vec<String> = v.failures.iter().map(|f| f.to_string()).collect();
        let r = &v.row;
        let _ = writeln!(
            o,
            "      <failure type=\"criterion\" message=\"{}\">{}: ratio {:.4}, lock {:.3} s, max slip {:.3}, epsilon {}, distance {:.2} m</failure>",
            escape(&message.join("; ")),
            escape(&v.scenario),
            r.ratio,
            r.lock_time_s,
            r.max_slip,
            crate::league::table::f3(r.adhesion_utilisation),
            r.stopping_distance_m
        );
        o.push_str("    </testcase>\n");
    }
    o.push_str("  </testsuite>\n</testsuites>\n");
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_what_xml_cannot_carry() {
        assert_eq!(escape("a<b & \"c\" 'd'>\u{1}"), "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;");
    }
}
