#!/usr/bin/env python3
"""Plot the tracking error of a halc controller log (MCAP, ros2msg schemas, CDR messages).

Decodes the log with the independent Python tooling, not with halc:

    pip install mcap mcap-ros2-support matplotlib
    python3 examples/plot_log.py controller.mcap --out error.png

`--dump N` also prints the first N cycles of `/controller/state` as
`cycle K BITS0 BITS1 ...` (the IEEE-754 bits of each error in hex, so exact), which the halc
test suite compares with what it wrote.
"""

import argparse
import math
import struct
import sys

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

STATE_TOPIC = "/controller/state"


def decoded_state_messages(f):
    """Yields decoded /controller/state messages; reads a crashed (unfinished) log linearly."""
    reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
    try:
        reader.get_summary()  # a finished log has a footer and a summary
    except McapError as e:
        print(f"warning: log not finalised ({e}); reading it linearly", file=sys.stderr)
        f.seek(0)
        reader = NonSeekingReader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        try:
            # File order: sorting by log time would read everything before yielding anything.
            for item in reader.iter_decoded_messages(topics=[STATE_TOPIC], log_time_order=False):
                yield item
        except McapError as e:
            print(f"warning: log ends early ({e})", file=sys.stderr)
        return
    yield from reader.iter_decoded_messages(topics=[STATE_TOPIC])


def load_errors(path):
    """Returns (cycles, times_s, errors) with errors[i] the per-joint error list of cycle i."""
    cycles, times, errors = [], [], []
    with open(path, "rb") as f:
        for _schema, _channel, message, msg in decoded_state_messages(f):
            cycles.append(msg.cycle)
            times.append(message.log_time / 1e9)
            errors.append(list(msg.error))
    return cycles, times, errors


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", help="controller log (.mcap)")
    parser.add_argument("--out", help="PNG to write (default: <log>-error.png)")
    parser.add_argument("--dump", type=int, default=0, metavar="N",
                        help="print the first N cycles' errors as IEEE-754 bits")
    parser.add_argument("--no-plot", action="store_true", help="do not write a figure")
    args = parser.parse_args()

    cycles, times, errors = load_errors(args.log)
    if not cycles:
        print(f"{args.log}: no {STATE_TOPIC} messages", file=sys.stderr)
        return 1
    dof = len(errors[0])
    print(f"{args.log}: {len(cycles)} cycles, dof {dof}, "
          f"cycles {cycles[0]}..{cycles[-1]}")
    for c, e in list(zip(cycles, errors))[: args.dump]:
        bits = (struct.unpack("<Q", struct.pack("<d", x))[0] for x in e)
        print("cycle", c, " ".join(f"{b:016x}" for b in bits))

    if args.no_plot:
        return 0
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = times[0]
    t = [x - t0 for x in times]
    fig, axes = plt.subplots(dof, 1, sharex=True, figsize=(8, 2.2 * dof), squeeze=False)
    for j in range(dof):
        ax = axes[j][0]
        # Non-finite values (a faulted cycle) are left as gaps.
        y = [e[j] if math.isfinite(e[j]) else math.nan for e in errors]
        ax.plot(t, y, linewidth=0.8)
        ax.set_ylabel(f"e{j + 1} [rad]")
        ax.grid(True, alpha=0.3)
    axes[0][0].set_title("Tracking error e = q - q_d")
    axes[-1][0].set_xlabel("time since first cycle [s]")
    fig.tight_layout()
    out = args.out or (args.log.rsplit(".", 1)[0] + "-error.png")
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
