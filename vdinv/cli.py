"""The ``vdinv`` command. Bad input: one line on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from vdinv import __version__
from vdinv.errors import InputError, check_number


def _ablation(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from vdinv.ablation import AblationSetup, cells, run_grid
    from vdinv.ablation_report import write_report
    from vdinv.config import load_toml

    setup = load_toml(AblationSetup, args.setup) if args.setup else AblationSetup()
    if args.quick:
        setup = setup.quick()
    workers = int(check_number("--workers", args.workers, 1, integer=True))
    out = Path(args.out)
    bar = lambda it: tqdm(it, total=sum(1 for _ in cells()), desc="ablation", unit="cell", file=sys.stderr)  # noqa: E731
    if workers == 1:
        results = run_grid(setup, cache=out / "cells", progress=bar)
    else:
        with ProcessPoolExecutor(workers) as pool:
            results = run_grid(setup, cache=out / "cells", executor=pool, progress=bar)
    write_report(out, setup, results, "vdinv " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    print(f"wrote {out / 'ablation.md'}, {out / 'ablation.json'} and {len({r.record['left'] + r.record['right'] for r in results})} figures")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vdinv", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--version", action="version", version=f"vdinv {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    a = sub.add_parser("ablation", help="reproduce the seed's 2D ablation grid (5 target pairs x 2 inits x 7 configs)",
                       description="Reproduce the seed's 2D ablation: writes DIR/ablation.json, DIR/ablation.md and one "
                                   "figure per row. Finished cells are kept in DIR/cells and reused when rerun.")
    a.add_argument("--out", required=True, metavar="DIR", help="output folder")
    a.add_argument("--quick", action="store_true", help="small, fast version of the grid (for tests)")
    a.add_argument("--setup", metavar="FILE", help="TOML file of the setup (default: the built-in one, "
                                                   "as in scenes/ablation-2d.toml)")
    a.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="local worker processes (default: the number of cores)")
    a.set_defaults(run=_ablation)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.run(args)
    except InputError as err:
        print(f"vdinv {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vdinv {args.command}: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
