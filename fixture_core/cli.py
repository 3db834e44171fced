"""Command line: ``python -m fixture_core solve PART.stl [options]``.

Prints the result's JSON on stdout (or writes it to ``--json OUT``), a one-line summary on
stderr, and, on a terminal, a progress bar over the starts of the multi-start search.
``--glb OUT.glb`` writes the fixture for 3-D viewers (:mod:`fixture_core.export`). Exit status: 0 success, 2 bad input,
3 no form-closure fixture exists.
"""

from __future__ import annotations

import argparse
import json
import sys

from .bodies import BODY_MODES
from .errors import FixtureError, MultipleBodiesError, NoFormClosureError
from .solver import solve

__all__ = ["main"]

EXIT_OK, EXIT_BAD_INPUT, EXIT_NO_FIXTURE = 0, 2, 3


def _int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated face indices, got {text!r}") from exc


class _Progress:
    """A tqdm bar on stderr over the multi-start search: starts done, phase, best quality.

    The solver's ``progress(phase, iteration, best_quality)`` does not say which start it is
    in, so starts are counted from its reports: a start ends with ``optimize`` and the next
    one begins with ``search`` or with the optimiser's iteration counter back at 1. The count
    is held below ``restarts`` until the ``regions`` phase, which comes after the last start.
    """

    #: Least seconds between two redraws.
    MIN_INTERVAL_S = 0.1

    def __init__(self, stream, restarts: int):
        from tqdm import tqdm

        self.restarts = max(1, int(restarts))
        self.bar = tqdm(total=self.restarts, desc="load", unit="start", file=stream,
                        leave=False, dynamic_ncols=True, mininterval=self.MIN_INTERVAL_S,
                        bar_format="{desc:<12} {bar} {n_fmt}/{total_fmt} starts "
                                   "[{elapsed}]{postfix}")
        self.phase, self.iteration, self.starts = None, 0, 0

    def _count(self, phase, iteration):
        if phase in ("regions", "upper_bound"):
            return self.restarts
        new_start = (self.phase == "optimize" and phase == "search") or (
            phase == "optimize" and self.phase == "optimize" and iteration == 1
            and self.iteration > 1)
        return min(self.starts + new_start, self.restarts - 1)

    def __call__(self, phase, iteration, best):
        starts = self._count(phase, iteration)
        if starts != self.starts:
            self.bar.update(starts - self.starts)
            self.starts = starts
        self.phase, self.iteration = phase, iteration
        self.bar.set_description_str(phase, refresh=False)
        postfix = f"iteration {iteration}" + ("" if best is None else f", best Q {best:.4f}")
        self.bar.set_postfix_str(postfix, refresh=False)
        self.bar.update(0)  # redraws at most every mininterval
        return False

    def done(self):
        self.bar.close()


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fixture_core", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("solve", help="find a fixture and its ICRs for an STL part")
    s.add_argument("part", help="STL file (binary or ASCII)")
    s.add_argument("--contacts", type=int, default=7)
    s.add_argument("--alpha", type=float, default=0.75)
    s.add_argument("--restarts", type=int, default=5)
    s.add_argument("--alternatives", type=int, default=0)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--method", choices=["exact", "paper"], default="exact")
    s.add_argument("--fixed", type=_int_list, default=[], help="input face indices, e.g. 3,17")
    s.add_argument("--forbid-faces", type=_int_list, default=[], help="input face indices")
    s.add_argument("--min-distance", type=float, default=0.0)
    s.add_argument("--target-candidates", type=int, default=20_000)
    s.add_argument("--max-edge", type=float, default=None)
    s.add_argument("--torque-scale", type=float, default=None)
    s.add_argument("--no-upper-bound", action="store_true")
    s.add_argument("--body", type=int, default=None,
                   help="solve this body of a file with several (index as listed when the "
                        "file is refused; 0 is the largest by volume, or by area if any body "
                        "is open); the other bodies' faces are forbidden")
    s.add_argument("--bodies", choices=list(BODY_MODES), default="one",
                   help="'one' (default): refuse a file with several bodies unless --body "
                        "picks one; 'rigid': fixture them as one rigid assembly")
    s.add_argument("--json", metavar="OUT", help="write the JSON here instead of stdout")
    s.add_argument("--contact-mesh", metavar="OUT.stl", help="export the contact mesh")
    s.add_argument("--glb", metavar="OUT.glb",
                   help="export the fixture as glTF: regions coloured, contacts marked")
    return p


def main(argv=None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, which is our code too
        return int(exc.code or 0)
    progress = _Progress(sys.stderr, args.restarts) if sys.stderr.isatty() else None
    try:
        result = solve(
            args.part,
            contacts=args.contacts,
            alpha=args.alpha,
            restarts=args.restarts,
            alternatives=args.alternatives,
            seed=args.seed,
            method=args.method,
            fixed=args.fixed,
            forbidden={"faces": args.forbid_faces} if args.forbid_faces else None,
            min_distance=args.min_distance,
            target_candidates=args.target_candidates,
            max_edge=args.max_edge,
            torque_scale=args.torque_scale,
            upper_bound=not args.no_upper_bound,
            body=args.body,
            bodies=args.bodies,
            progress=progress,
        )
    except NoFormClosureError as exc:
        _done(progress)
        print(f"error: {exc.message}", file=sys.stderr)
        return EXIT_NO_FIXTURE
    except MultipleBodiesError as exc:
        _done(progress)
        lines = getattr(exc, "lines", None) or [exc.message]
        print("error: " + "\n  ".join(lines), file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FixtureError, OSError) as exc:
        _done(progress)
        print(f"error: {getattr(exc, 'message', None) or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    _done(progress)
    data = result.to_dict()
    text = json.dumps(data, indent=1)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text)
    else:
        sys.stdout.write(text + "\n")
    if args.contact_mesh:
        result.contact_set.to_trimesh().export(args.contact_mesh)
    if args.glb:
        from .export import to_glb

        with open(args.glb, "wb") as fh:
            fh.write(to_glb(data, result.contact_set.to_trimesh()))
    ratio = data["quality_ratio"]
    print(
        f"quality {data['fixture']['quality']:.4f} (initial {data['initial_fixture']['quality']:.4f}"
        + (f", {ratio:.0%} of the upper limit" if ratio else "")
        + f"), {data['frame']['candidate_count']} candidates, ICR alpha {data['icr']['alpha']}: "
        f"{data['icr']['fixture_count']} fixtures, {data['stats']['seconds']['total']:.2f} s"
        + (f"; {len(data['warnings'])} warning(s)" if data["warnings"] else ""),
        file=sys.stderr,
    )
    return EXIT_OK


def _done(progress):
    if progress is not None:
        progress.done()
