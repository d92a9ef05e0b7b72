"""`abs-hil suite --junit` against the JUnit structure CI tools read: the
file validates against tests/interop/junit.xsd (xmlschema), junitparser (the
reader many CI tools' helpers use) reads it, and its counts and failures are
the ones expected. Usage: python junit_check.py FILE.xml TESTS FAILED [CASE ...]
where CASE names a testcase that must have failed."""
import sys

import junitparser
import xmlschema


def main() -> int:
    path, tests, failed, cases = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4:]
    xmlschema.XMLSchema("tests/interop/junit.xsd").validate(path)
    xml = junitparser.JUnitXml.fromfile(path)
    suites = list(xml) if isinstance(xml, junitparser.JUnitXml) else [xml]
    seen, bad = 0, {}
    for suite in suites:
        for case in suite:
            seen += 1
            for r in case.result:
                if isinstance(r, junitparser.Failure):
                    bad[case.name] = r.message
    errors = []
    if seen != tests:
        errors.append(f"{seen} testcases, expected {tests}")
    if len(bad) != failed:
        errors.append(f"{len(bad)} failures, expected {failed}: {bad}")
    for name in cases:
        msg = bad.get(name)
        if msg is None or not any(c.isdigit() for c in msg):
            errors.append(f"{name!r} should fail with its criterion and value, got {msg!r}")
    for e in errors:
        print("junit_check:", e)
    print(f"junit_check: {path}: valid, {seen} testcases, {len(bad)} failed")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
