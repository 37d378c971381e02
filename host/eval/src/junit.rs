//! A report's checks as JUnit XML, the format CI systems (GitLab, Jenkins, GitHub's test
//! reporters) read: one test suite, one test case per check; a failed check is a `<failure>`
//! whose body is its details, a skipped one `<skipped>`, a passed one carries its reason as
//! `<system-out>`.

use std::fmt::Write as _;

use crate::report::{Report, Status};

fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // XML 1.0 forbids most control characters even escaped.
            c if (c as u32) < 0x20 && !matches!(c, '\n' | '\r' | '\t') => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// The checks as JUnit XML: one test suite, one test case per check.
pub fn junit_xml(report: &Report) -> String {
    let count = |s: Status| report.checks.iter().filter(|c| c.status == s).count();
    let (tests, failures, skipped) = (
        report.checks.len(),
        count(Status::Fail),
        count(Status::Skip),
    );
    let suite = xml_escape(&format!("hymes validate {}", report.program.name));
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    // Writing to a String cannot fail.
    let _ = writeln!(
        x,
        "<testsuites name=\"hymes validate\" tests=\"{tests}\" failures=\"{failures}\" \
         errors=\"0\" skipped=\"{skipped}\" time=\"{:.3}\">",
        report.execution.seconds
    );
    let _ = writeln!(
        x,
        "  <testsuite name=\"{suite}\" tests=\"{tests}\" failures=\"{failures}\" errors=\"0\" \
         skipped=\"{skipped}\" time=\"{:.3}\">",
        report.execution.seconds
    );
    for c in &report.checks {
        let _ = write!(
            x,
            "    <testcase classname=\"hymes.validate\" name=\"{}\"",
            xml_escape(&c.name)
        );
        let reason = xml_escape(&c.reason);
        match c.status {
            Status::Pass => {
                let _ = writeln!(
                    x,
                    ">\n      <system-out>{reason}</system-out>\n    </testcase>"
                );
            }
            Status::Skip => {
                let _ = writeln!(
                    x,
                    ">\n      <skipped message=\"{reason}\"/>\n    </testcase>"
                );
            }
            Status::Fail => {
                let body = xml_escape(&c.details.join("\n"));
                let _ = writeln!(
                    x,
                    ">\n      <failure message=\"{reason}\" type=\"{}\">{body}</failure>\n    </testcase>",
                    xml_escape(&c.name)
                );
            }
        }
    }
    x.push_str("  </testsuite>\n</testsuites>\n");
    x
}
