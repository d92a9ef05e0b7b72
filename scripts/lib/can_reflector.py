"""The python-can peer of examples/can_reflector.rs (issue 11 item 3).

The loop a user would write instead of our controller node: python-can's
socketcan bus, a kernel filter on the wheel-speed frame, and for every one
received a duty frame sent back (identifiers from dbc/abs_hil.dbc through
cantools; constant zero payload: the point is the I/O path).

Latency per answered frame has the controller's definition: the kernel's
receive timestamp (python-can asks for SO_TIMESTAMPNS and gives it as
Message.timestamp, CLOCK_REALTIME seconds) to the wall clock read right after
bus.send() returns.

Usage: python can_reflector.py IFACE [--seconds S] [--idle-ms MS] [--dbc FILE]
Stops after S seconds (default 60), or once no frame has come for MS ms after
the first one (default 1000), and prints one JSON object on stdout with the
same fields as the Rust reflector's.
"""

import argparse
import json
import math
import os
import re
import resource
import sys
import time

import can


def percentiles(samples_ns):
    """p50/p90/p99/p99.9/max in microseconds, as hdrhistogram's
    value_at_quantile gives them (the smallest sample with at least that
    fraction of the samples at or below it)."""
    s = sorted(samples_ns)
    n = len(s)

    def at(q):
        if n == 0:
            return 0.0
        return s[min(n - 1, max(0, math.ceil(q * n) - 1))] / 1000.0

    return {
        "count": n,
        "p50_us": at(0.5),
        "p90_us": at(0.9),
        "p99_us": at(0.99),
        "p999_us": at(0.999),
        "max_us": (s[-1] / 1000.0) if n else 0.0,
    }


def frame_ids(dbc_path, *names):
    """The identifiers of the named messages (`BO_ <id> <Name>: ...`)."""
    ids = {}
    with open(dbc_path, encoding="utf-8") as f:
        for line in f:
            m = re.match(r"BO_\s+(\d+)\s+(\w+)\s*:", line)
            if m:
                ids[m.group(2)] = int(m.group(1))
    missing = [n for n in names if n not in ids]
    if missing:
        sys.exit("can_reflector.py: %s: no message %s" % (dbc_path, ", ".join(missing)))
    return [ids[n] & 0x1FFFFFFF for n in names]


def cpu_s(who):
    r = resource.getrusage(who)
    return r.ru_utime, r.ru_stime


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("iface")
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--idle-ms", type=float, default=1000.0)
    p.add_argument("--dbc", default=os.path.join(here, "..", "..", "dbc", "abs_hil.dbc"))
    a = p.parse_args()

    rx_id, tx_id = frame_ids(a.dbc, "WheelSpeeds", "PwmDuty")
    try:
        bus = can.Bus(
            interface="socketcan",
            channel=a.iface,
            can_filters=[{"can_id": rx_id, "can_mask": 0x7FF, "extended": False}],
        )
    except OSError as e:
        sys.exit("can_reflector.py: cannot open CAN interface %r: %s" % (a.iface, e))
    answer = can.Message(arbitration_id=tx_id, is_extended_id=False, data=bytes(8))
    print("ready", file=sys.stderr, flush=True)

    lat = []
    received = sent = send_errors = 0
    idle = a.idle_ms / 1000.0
    t0 = time.monotonic()
    u0, s0 = cpu_s(resource.RUSAGE_THREAD)
    last = None
    try:
        while time.monotonic() - t0 < a.seconds:
            msg = bus.recv(timeout=0.1)
            if msg is not None:
                received += 1
                last = time.monotonic()
                try:
                    bus.send(answer)
                except can.CanError:
                    send_errors += 1
                    continue
                sent += 1
                lat.append(time.time_ns() - round(msg.timestamp * 1e9))
            if last is not None and time.monotonic() - last >= idle:
                break
    finally:
        bus.shutdown()
    wall = time.monotonic() - t0
    u1, s1 = cpu_s(resource.RUSAGE_THREAD)
    pu, ps = cpu_s(resource.RUSAGE_SELF)  # since the process started (imports too)
    per_s = (lambda x: x / wall) if wall > 0 else (lambda x: 0.0)
    out = {
        "program": "can_reflector.py (python-can %s, Python %s)" % (can.__version__, sys.version.split()[0]),
        "iface": a.iface,
        "frames_received": received,
        "frames_sent": sent,
        "send_errors": send_errors,
        "latency": percentiles(lat),
        "cpu": {
            "wall_s": wall,
            "thread_user_s_per_s": per_s(u1 - u0),
            "thread_system_s_per_s": per_s(s1 - s0),
            "process_user_s_per_s": per_s(pu),
            "process_system_s_per_s": per_s(ps),
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
