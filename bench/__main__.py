"""Run the benchmarks: ``python -m bench`` (all) or ``python -m bench sim tlog`` (by name);
``python -m bench fleet --json --hold 30`` hands the options to that one benchmark."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import bench


def main(argv: list[str]) -> int:
    names = sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules(bench.__path__)
                   if m.name.startswith("bench_"))
    first = next((i for i, a in enumerate(argv) if a.startswith("-")), len(argv))
    argv, options = argv[:first], argv[first:]     # python -m bench fleet --json --hold 30
    chosen = argv or names
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}; have: {', '.join(names)}")
        return 2
    for name in chosen:
        module = importlib.import_module(f"bench.bench_{name}")
        if options:
            if len(chosen) != 1:
                print("options go to one benchmark at a time")
                return 2
            module.main(options)            # the bench parses them (and prints JSON alone)
            continue
        print(f"== bench {name} ==", flush=True)
        module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
