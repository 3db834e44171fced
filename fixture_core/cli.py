"""Command line: ``python -m fixture_core solve PART [options]``.

``PART`` is STL, STEP (``.stp``/``.step``, tessellated at ``--tolerance``), OBJ, PLY, 3MF or
GLB; for STEP every contact carries its ``brep_face``, and ``--fixed-brep``/``--forbid-brep``
name B-rep faces.

Prints the result's JSON on stdout (or writes it to ``--json OUT``), a one-line summary on
stderr, and, on a terminal, a progress bar over the starts of the multi-start search.
``--glb OUT.glb`` writes the fixture for 3-D viewers (:mod:`fixture_core.export`). Every
``solve()`` parameter is an option; ``--params FILE.json`` reads them in the JSON of
``POST /v1/jobs`` (boxes, spheres, cones, fixed points), and flags override the file. Exit
status: 0 success, 2 bad input, 3 no form-closure fixture exists.
"""

from __future__ import annotations

import argparse
import json
import sys

from .bodies import BODY_MODES
from .errors import FixtureError, InvalidParameterError, MultipleBodiesError, NoFormClosureError
from .params import DEFAULT_RESTARTS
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


#: Keys of the ``POST /v1/jobs`` body that the CLI reads (and the two it ignores).
PARAM_KEYS = ("contacts", "fixed", "forbidden", "min_distance", "alpha", "restarts", "kicks",
              "alternatives", "seed", "method", "torque_scale", "target_candidates",
              "max_edge", "upper_bound", "min_quality", "zones", "body", "bodies",
              "max_triangles", "linear_deflection", "time_budget_s")
IGNORED_KEYS = ("mesh_id", "time_limit_s")


def _contacts(text: str):
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f'expected an integer or "auto", got {text!r}') from exc


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m fixture_core", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser(
        "solve", help="find a fixture and its ICRs for a part (STL, STEP, OBJ, PLY, 3MF, GLB)",
        description="Every option is a parameter of fixture_core.solve(). Constraints that do "
                    "not fit flags (boxes, spheres, cones, points) come from --params FILE.json, "
                    "in the JSON of POST /v1/jobs; flags given override the file.")
    s.add_argument("part", help="the part: STL (binary or ASCII), STEP (.stp, .step), OBJ, "
                                "PLY, 3MF or GLB; the format is read from the bytes and the "
                                "name")
    s.add_argument("--params", metavar="FILE.json",
                   help="solver parameters as in the body of POST /v1/jobs (mesh_id and "
                        "time_limit_s are ignored); flags override them")
    add = s.add_argument
    add("--contacts", type=_contacts, help='number of contacts (7-64, default 7), or "auto": '
        "the smallest count from 7 to 12 reaching --min-quality")
    add("--alpha", type=float, help="ICR quality ratio in (0, 1) (default 0.75)")
    add("--restarts", type=int, help="seeded starts before the kicks (default 4)")
    add("--kicks", type=int, help="iterated-local-search rounds on the best starts (default 400)")
    add("--time-budget", dest="time_budget_s", type=float, metavar="SECONDS",
        help="wall-clock seconds for the whole solve: the search then runs starts and kicks "
             "until its deadline instead of --restarts/--kicks (not reproducible)")
    add("--alternatives", type=int, help="distinct runners-up to return (default 0)")
    add("--seed", type=int, help="random seed (default 0)")
    add("--method", choices=["exact", "paper"], help="Algorithm 2 variant (default exact)")
    add("--fixed", type=_int_list, help="contacts fixed beforehand, as input face indices, "
        "e.g. 3,17 (points: use --params)")
    add("--forbid-faces", type=_int_list, help="input face indices no contact may use "
        "(replaces forbidden.faces of --params; boxes, spheres, cones: use --params)")
    add("--fixed-brep", type=_int_list, help="STEP: one fixed contact on each of these B-rep "
        "faces, e.g. 4,7 (added after --fixed)")
    add("--forbid-brep", type=_int_list, help="STEP: B-rep faces no contact may use (replaces "
        "forbidden.brep_faces of --params)")
    add("--tolerance", type=float, dest="linear_deflection", help="STEP: tessellation "
        "tolerance (linear deflection) in the file's length unit (default 0.001 x the part "
        "size)")
    add("--min-distance", type=float, help="least distance between contacts, model units "
        "(default 0)")
    add("--target-candidates", type=int, help="about this many contact candidates "
        "(default 20000)")
    add("--max-edge", type=float, help="longest edge of the contact mesh (overrides "
        "--target-candidates; inf: the input triangles)")
    add("--torque-scale", type=float, help="torque scale L (default: the largest distance "
        "from the centre of mass to the surface)")
    add("--upper-bound", action=argparse.BooleanOptionalAction, default=None,
        help="solve section 2.3's upper quality limit (default on)")
    add("--min-quality", type=float, help="below this quality the solver finds the cause and "
        "warns (default 0.05)")
    add("--zones", choices=["proven", "paper"], help="ICR zones with fixed contacts "
        "(default proven)")
    add("--body", type=int, help="solve this body of a file with several (index as listed "
        "when the file is refused; 0 is the largest by volume, or by area if any body is "
        "open); the other bodies' faces are forbidden")
    add("--bodies", choices=list(BODY_MODES), help="'one' (default): refuse a file with "
        "several bodies unless --body picks one; 'rigid': fixture them as one rigid assembly")
    add("--max-triangles", type=int, help="refuse larger files before parsing them")
    add("--json", metavar="OUT", help="write the JSON here instead of stdout")
    add("--contact-mesh", metavar="OUT.stl", help="export the contact mesh")
    add("--glb", metavar="OUT.glb", help="export the fixture as glTF: regions coloured, "
        "contacts marked")
    return p


def solve_kwargs(args) -> dict:
    """``solve()`` keyword arguments: ``--params`` file first, flags over it.

    Raises
    ------
    InvalidParameterError
        An unreadable file, or a key that is not a solver parameter.
    """
    params: dict = {}
    if args.params:
        try:
            with open(args.params) as fh:
                params = json.load(fh)
        except (OSError, ValueError) as exc:
            raise InvalidParameterError(f"--params {args.params}: {exc}", parameter="params") from None
        if not isinstance(params, dict):
            raise InvalidParameterError(f"--params {args.params}: expected a JSON object",
                                        parameter="params")
        unknown = sorted(set(params) - set(PARAM_KEYS) - set(IGNORED_KEYS))
        if unknown:
            raise InvalidParameterError(
                f"--params {args.params}: unknown parameters {unknown}; known: "
                f"{list(PARAM_KEYS)}", parameter=unknown[0])
        params = {k: v for k, v in params.items() if k not in IGNORED_KEYS}
    for key in PARAM_KEYS:
        value = getattr(args, key, None)
        if value is not None:
            params[key] = value
    if args.forbid_faces is not None:
        params["forbidden"] = {**(params.get("forbidden") or {}), "faces": args.forbid_faces}
    if args.forbid_brep is not None:
        params["forbidden"] = {**(params.get("forbidden") or {}),
                               "brep_faces": args.forbid_brep}
    if args.fixed_brep:
        params["fixed"] = [*(params.get("fixed") or []),
                           *({"brep_face": k} for k in args.fixed_brep)]
    forbidden = params.get("forbidden")
    if isinstance(forbidden, dict):
        # As the service does: an empty list of cones must not mean "no approach allowed"
        # (and B-rep face 0 is a value).
        params["forbidden"] = {k: v for k, v in forbidden.items()
                               if v is not None and v != [] and v != {}} or None
    return params


def main(argv=None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, which is our code too
        return int(exc.code or 0)
    progress = None
    try:
        kwargs = solve_kwargs(args)
        if sys.stderr.isatty():
            progress = _Progress(sys.stderr, kwargs.get("restarts", DEFAULT_RESTARTS))
        result = solve(args.part, progress=progress, **kwargs)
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
    codes = [w["code"] for w in data["warnings"]]
    print(
        f"quality {data['fixture']['quality']:.4f} (initial {data['initial_fixture']['quality']:.4f}"
        + (f", {ratio:.0%} of the upper limit" if ratio else "")
        + f"), {len(data['fixture']['contacts'])} contacts, "
        f"{data['frame']['candidate_count']} candidates, ICR alpha {data['icr']['alpha']}: "
        f"{data['icr']['fixture_count']} fixtures, {data['stats']['seconds']['total']:.2f} s"
        + (f"; warnings: {', '.join(codes)}" if codes else ""),
        file=sys.stderr,
    )
    return EXIT_OK


def _done(progress):
    if progress is not None:
        progress.done()
