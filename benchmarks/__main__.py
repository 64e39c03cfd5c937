"""``python -m benchmarks [--only NAME ...] [--markdown FILE]``: print the benchmark table."""

from __future__ import annotations

import argparse
import importlib
import os
import platform
import sys

import pipeline  # noqa: F401  (numba cache dir)

SUITES = ["bench_codec", "bench_stages", "bench_chains", "bench_rerun", "bench_system", "bench_replay"]


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numba single-threaded"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    p.add_argument("--only", nargs="+", choices=SUITES, help="run only these suites")
    p.add_argument("--markdown", help="also write the table to this file")
    args = p.parse_args(argv)
    from .timing import table
    rows, notes = [], []
    for name in args.only or SUITES:
        mod = importlib.import_module(f"benchmarks.{name}")
        print(f"running {name} ...", file=sys.stderr, flush=True)
        out = mod.run()
        if isinstance(out, tuple):
            out, more = out
            notes += more
        rows += out
    text = f"Machine: {machine()}\n\n{table(rows)}\n" + "".join(f"\n- {n}" for n in notes) + "\n"
    print(text)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
