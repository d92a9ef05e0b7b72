"""Our packing plan against cantools, byte for byte (issue 9): every vector
that tests/rig.rs wrote for an example rig DBC (DIR/<DBC stem>_vectors.json:
the classic one and the CAN FD one) is encoded by cantools from the same
physical values and must give the same bytes; cantools must decode our bytes
to the same values. Usage: python rig_cantools.py DIR DBC"""
import json
import math
import pathlib
import sys

import cantools


def main() -> int:
    directory, dbc_path = sys.argv[1], sys.argv[2]
    db = cantools.database.load_file(dbc_path, strict=True)
    vectors = json.load(open(f"{directory}/{pathlib.Path(dbc_path).stem}_vectors.json"))
    bad = 0
    for v in vectors:
        msg = db.get_message_by_name(v["message"])
        ours = bytes.fromhex(v["data"])
        theirs = msg.encode(v["values"], scaling=True, strict=True)
        if theirs != ours:
            bad += 1
            if bad <= 5:
                print(f"{msg.name}: cantools {theirs.hex()} ours {ours.hex()} for {v['values']}")
        back = msg.decode(ours, decode_choices=False, scaling=True)
        for name, want in v["values"].items():
            got = float(back[name])
            if not math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-9):
                bad += 1
                if bad <= 5:
                    print(f"{msg.name}.{name}: cantools decodes {got}, we wrote {want}")
    fd = sum(1 for v in vectors if len(v["data"]) > 16)
    print(f"rig_cantools: {len(vectors)} frames of {dbc_path} ({fd} of them CAN FD), {bad} mismatches")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
