#!/usr/bin/env bash
# The full test suite, as CI runs it (.ci/run) and as developers run it:
#  1. unit, closed-loop, CLI and DBC tests on the in-process bus;
#  2. the SocketCAN tests (tests/vcan.rs) over a real vcan0: the test binary is
#     built here and run through scripts/vcan-run.sh, natively where the kernel
#     has vcan, otherwise inside a throwaway QEMU guest. They fail, never skip,
#     when no vcan can be had.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo test --release

if [ -f tests/vcan.rs ]; then
  # The runner boots the guest once per test binary; tests run one at a time
  # because they share vcan0.
  CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER="bash $PWD/scripts/vcan-run.sh" \
    cargo test --release --test vcan -- --test-threads=1
fi
