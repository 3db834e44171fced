"""Checks of a job's parameters that need its mesh or the settings, before it is accepted.

The pydantic models check each field alone. What remains depends on the mesh (face indices
are bounded by the file's triangle count, stored at upload) or on the settings (the time
limit), and all of it is checked here, so that a bad job is a ``422`` naming the field
instead of a job that fails in a worker later. Last comes :func:`fixture_core.check_job`
(the part-relative ranges, snapping, and the predicted size against the job limits), the
same check the worker repeats before it solves.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import get_args

from pydantic import ValidationError

import fixture_core as fc
from fixture_core.bodies import multiple_bodies_error
from fixture_core.params import fixed_points

from .core.config import Settings
from .core.problems import field_error, validation_problem
from .models import (
    FixedBrepFace,
    FixedBrepFaces,
    FixedFace,
    FixedPoint,
    JobSettings,
    Units,
    error_location,
)
from .storage import MeshRecord, mesh_geometry

__all__ = ["brep_params", "check_callback", "check_size", "check_units", "face_items",
           "out_of_range", "parse_settings_json", "request_hash", "resolve_job"]


def face_items(items, field: str):
    """``(i, face, path)`` of the items of ``fixed``/``contacts`` given by triangle index
    (a bare index or ``{"face": f}``); points and B-rep faces are checked elsewhere."""
    for i, item in enumerate(items):
        if isinstance(item, (FixedPoint, FixedBrepFace, FixedBrepFaces)):
            continue
        if isinstance(item, FixedFace):
            yield i, item.face, [field, i, "face"]
        else:
            yield i, item, [field, i]


def out_of_range(path: list, face: int, n: int) -> dict:
    """The field error of a triangle index past the mesh's ``n`` triangles."""
    return field_error(path, f"face {face} is out of range: the mesh has {n} triangles "
                             f"(0..{n - 1})")


def resolve_job(settings_in: JobSettings, mesh: MeshRecord, settings: Settings,
                blob_path: Path | None = None) -> dict:
    """Check ``settings_in`` against ``mesh`` and the service; return the stored params.

    Last, :func:`fixture_core.check_job` checks the parameters that depend on the part's
    size, the fixed points' distances to the surface (read from ``blob_path``), and the
    job's predicted size against :meth:`Settings.job_limits`: the same call the worker
    makes before it solves, so that a job is refused here rather than failed there.

    Returns
    -------
    dict
        JSON-ready parameters with every default filled in, ``time_limit_s`` included.

    Raises
    ------
    ProblemError
        ``validation-error`` (422) listing every offending field.
    fixture_core.MultipleBodiesError
        ``multiple-bodies`` (422): the mesh has several bodies and neither ``body`` nor
        ``bodies="rigid"`` says what to solve; ``bodies`` lists them.
    fixture_core.InvalidParameterError
        ``invalid-parameter``, ``snap-too-far`` or ``limit-exceeded`` (422), naming the
        parameter (and the limit with the predicted value).
    """
    n = mesh.triangles
    errors: list[dict] = []
    # callback_url is the job's, not the solver's: stored in its own column.
    params = settings_in.model_dump(mode="json", exclude={"mesh_id", "callback_url"})
    params["fixed"], params["forbidden"] = _brep_params(settings_in, mesh, errors)

    fixed_faces: dict[int, int] = {}
    for i, face, path in face_items(settings_in.fixed, "fixed"):
        if face >= n:
            errors.append(out_of_range(path, face, n))
        elif face in fixed_faces:
            errors.append(field_error(path, f"face {face} is fixed twice (also fixed[{fixed_faces[face]}])"))
        else:
            fixed_faces[face] = i
    least = 7 if settings_in.contacts == "auto" else settings_in.contacts
    if len(params["fixed"]) >= least:
        errors.append(field_error(
            ["fixed"], f"{len(params['fixed'])} fixed contacts leave none to place: "
                       f"there must be fewer than contacts={least}"))

    forbidden = settings_in.forbidden
    if forbidden is not None and forbidden.faces:
        seen = set()
        for k, face in enumerate(forbidden.faces):
            if face >= n:
                errors.append(out_of_range(["forbidden", "faces", k], face, n))
            seen.add(face)
        for face, i in fixed_faces.items():
            if face in seen:
                errors.append(field_error(["fixed", i], f"face {face} is both fixed and forbidden"))
        if len(seen & set(range(n))) == n:
            errors.append(field_error(["forbidden", "faces"],
                                      f"all {n} faces are forbidden: no contact can be placed"))

    count = int(mesh.summary.get("bodies", 1))
    listed = mesh.summary.get("body_details")
    if settings_in.body is not None and settings_in.bodies == "rigid":
        errors.append(field_error(["body"], f"body={settings_in.body} solves one body, "
                                            f"bodies='rigid' all of them: pass one of the two"))
    elif settings_in.body is not None and settings_in.body >= count:
        errors.append(field_error(["body"], f"body {settings_in.body} is out of range: the "
                                            f"mesh has {count} bod{'y' if count == 1 else 'ies'} "
                                            f"(0..{count - 1})"))
    refuse_bodies = settings_in.body is None and settings_in.bodies == "one" and count > 1

    limit = settings_in.time_limit_s
    if limit is None:
        params["time_limit_s"] = settings.job_time_default_s
    elif limit > settings.job_time_max_s:
        errors.append(field_error(["time_limit_s"], f"{limit} s exceeds this service's maximum "
                                                    f"of {settings.job_time_max_s} s"))
    if settings_in.callback_url is not None:
        errors.extend(check_callback(settings_in.callback_url, settings))
    budget = settings_in.time_budget_s
    if budget is None:
        # Left out, so that a request without it keeps its fingerprint (request_hash).
        params.pop("time_budget_s", None)
    elif budget >= (effective := settings.job_time_default_s if limit is None else limit):
        errors.append(field_error(
            ["time_budget_s"], f"time_budget_s {budget} s must be below the job's time limit "
                               f"of {effective} s (time_limit_s)"))
    if errors:
        raise validation_problem(errors)
    if refuse_bodies:
        # Meshes stored before bodies were listed have only the count.
        raise multiple_bodies_error(listed or [], count)
    check_size(params, mesh, settings, blob_path)
    return params


def check_callback(url: str, settings: Settings) -> list[dict]:
    """The field errors of a job's ``callback_url`` (empty when the allow-list admits it).

    Resolves the host (blocking): every address must be allowed, see
    :mod:`service.webhooks.targets`.
    """
    from .webhooks.targets import AllowList, TargetRefused

    try:
        AllowList.parse(settings.webhook_allow).check(url)
    except TargetRefused as exc:
        return [field_error(["callback_url"], f"refused by the {exc.rule} rule: {exc}")]
    return []


def _brep_params(settings_in, mesh: MeshRecord, errors: list, field: str = "fixed") -> tuple:
    """The stored ``fixed`` (``{"brep_faces": [...]}`` spelled out as one ``{"brep_face"}``
    item each) and ``forbidden`` (``brep_face`` folded into ``brep_faces``), with an error
    for each B-rep index the mesh does not have.

    ``settings_in`` is a :class:`JobSettings` (``field="fixed"``) or an evaluation body
    (``field="contacts"``)."""
    count = mesh.summary.get("brep_face_count")
    if count is None and mesh.summary.get("brep_faces") is not None:
        count = len(mesh.summary["brep_faces"])

    def check(k: int, path: list) -> None:
        if count is None:
            errors.append(field_error(path, f"B-rep face {k} was given, but mesh {mesh.id} "
                                            f"has no B-rep faces (only STEP uploads have "
                                            f"them; this one is {mesh.format})"))
        elif k >= count:
            errors.append(field_error(path, f"unknown B-rep face {k}: the mesh has {count} "
                                            f"B-rep faces (0..{count - 1})"))

    fixed: list = []
    for i, item in enumerate(getattr(settings_in, field)):
        if isinstance(item, FixedBrepFace):
            check(item.brep_face, [field, i, "brep_face"])
            fixed.append({"brep_face": item.brep_face})
        elif isinstance(item, FixedBrepFaces):
            for j, k in enumerate(item.brep_faces):
                check(k, [field, i, "brep_faces", j])
                fixed.append({"brep_face": k})
        else:
            fixed.append(item if isinstance(item, int) else item.model_dump(mode="json"))
    forbidden = settings_in.forbidden
    if forbidden is None:
        return fixed, None
    listed = list(forbidden.brep_faces) + ([forbidden.brep_face]
                                           if forbidden.brep_face is not None else [])
    for j, k in enumerate(listed):
        path = (["forbidden", "brep_faces", j] if j < len(forbidden.brep_faces)
                else ["forbidden", "brep_face"])
        check(k, path)
    seen = set(listed)
    for i, item in enumerate(fixed):
        if isinstance(item, dict) and item.get("brep_face") in seen:
            errors.append(field_error([field, i], f"B-rep face {item['brep_face']} is both "
                                                  f"fixed and forbidden"))
    out = forbidden.model_dump(mode="json", exclude={"brep_face"})
    out["brep_faces"] = sorted(seen)
    return fixed, out


brep_params = _brep_params


def check_size(params: dict, mesh: MeshRecord, settings: Settings,
               blob_path: Path | None = None) -> fc.JobEstimate:
    """:func:`fixture_core.check_job` on a stored mesh; blocking (reads the file for points)."""
    solve_params = {k: v for k, v in params.items() if k != "time_limit_s"}
    points = [p for _, p in fixed_points(solve_params.get("fixed"))]
    if blob_path is not None and (points or not mesh.summary.get("measure")):
        measure, distances = mesh_geometry(blob_path, mesh.summary, points,
                                           settings.max_triangles)
    else:
        stored = mesh.summary.get("measure")
        measure, distances = (fc.PartMeasure(**stored) if stored else _bbox_measure(mesh)), None
    try:
        return fc.check_job(solve_params, measure, settings.job_limits(),
                            fixed_distances=distances if points else None)
    except fc.LimitExceededError as exc:
        # The problem names the service setting too, for the operator who may raise it.
        exc.details["setting"] = _SETTING_OF_LIMIT.get(exc.limit)
        raise


#: The service setting behind each fixture_core.JobLimits field.
_SETTING_OF_LIMIT = {"max_candidates": "job_max_candidates",
                     "max_result_bytes": "job_max_result_bytes",
                     "max_memory_bytes": "job_max_memory_bytes"}


def _bbox_measure(mesh: MeshRecord) -> fc.PartMeasure:
    # Only without the file (unit tests on records): the size from the bounding box, and
    # no refinement beyond the input.
    box = mesh.summary.get("bounding_box") or {"min": [0, 0, 0], "max": [1, 1, 1]}
    size = math.dist(box["min"], box["max"])
    return fc.PartMeasure(mesh.triangles, 0.0, 0.0, size)


def request_hash(mesh_id: str, params: dict, callback_url: str | None = None) -> str:
    """Fingerprint of a job request, for Idempotency-Key comparisons.

    Taken over the normalised parameters, so that spelling a default out or leaving it away
    is the same request. A ``callback_url`` counts too (left out when absent, so that the
    fingerprints of requests without one are those stored before webhooks existed).
    """
    request = {"mesh_id": mesh_id, "params": params}
    if callback_url is not None:
        request["callback_url"] = callback_url
    canonical = json.dumps(request, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def parse_settings_json(text: str | None, field: str = "params") -> JobSettings:
    """Parse the JSON ``params`` form field of ``POST /v1/solve`` (absent: all defaults)."""
    if text is None or not text.strip():
        return JobSettings()
    try:
        return JobSettings.model_validate_json(text)
    except ValidationError as exc:
        raise validation_problem([
            field_error([field, *error_location(err["loc"])], err["msg"], location="form")
            for err in exc.errors(include_url=False)
        ]) from None


def check_units(value: str | None, location: str) -> str | None:
    """Validate a declared unit (form field or query parameter)."""
    if value is None or value == "":
        return None
    if value not in get_args(Units):
        allowed = ", ".join(get_args(Units))
        raise validation_problem(
            [field_error(["units"], f"{value!r} is not one of {allowed}", location=location)]
        )
    return value
