#!/usr/bin/env python3
"""Sums a Chrome trace of the autograd profiler (build/train/train_bench --profile FILE) per operator.

    scripts/profile_summary.py FILE [--top N]

Prints the total milliseconds, calls and share of each operator name (the outermost event of each
thread only, so nested operators are not counted twice), forward and backward apart.
"""
import argparse
import collections
import json


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("trace")
    parser.add_argument("--top", type=int, default=25)
    args = parser.parse_args()
    with open(args.trace) as f:
        events = json.load(f)
    if isinstance(events, dict):
        events = events.get("traceEvents", [])
    complete = [e for e in events if e.get("ph") == "X" and "dur" in e]
    by_thread = collections.defaultdict(list)
    for e in complete:
        by_thread[e.get("tid")].append(e)
    totals = collections.Counter()
    calls = collections.Counter()
    for thread_events in by_thread.values():
        thread_events.sort(key=lambda e: (e["ts"], -e["dur"]))
        end = -1.0
        for e in thread_events:
            if e["ts"] >= end:  # Not nested in the previous outermost event.
                totals[e["name"]] += e["dur"] / 1000.0
                calls[e["name"]] += 1
                end = e["ts"] + e["dur"]
    whole = sum(totals.values())
    print(f"{'operator':70s} {'ms':>9s} {'calls':>6s} {'share':>6s}")
    for name, ms in totals.most_common(args.top):
        print(f"{name[-70:]:70s} {ms:9.1f} {calls[name]:6d} {100 * ms / whole:5.1f}%")
    print(f"{'all outermost events':70s} {whole:9.1f}")


if __name__ == "__main__":
    main()
