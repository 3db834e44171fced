"""``/v1/evaluations``: is an existing fixture good, and how far may each locator move?

Synchronous: the answer is the evaluation (``fixture_core.evaluate``). The request is checked
like a job first (face indices against the mesh, then ``fixture_core.check_job`` with the
service's job limits: part-relative ranges and the predicted contact-set size), so an
evaluation can be no larger than a job may be. It runs like an upload inspection, in a
one-shot process (:meth:`service.executors.inspect.Inspector.evaluate`), so that the API
process never holds a parsed mesh, and at most ``analysis_concurrency`` at once: a contact
set, the quality, Algorithm 3, and the upper limit unless ``upper_bound`` is false (about a
second on a 20,000-candidate part).
"""

from __future__ import annotations

from anyio import to_thread
from fastapi import APIRouter, Request
from fastapi.responses import Response

from ...core.problems import field_error, validation_problem
from ...models import (
    Evaluation,
    EvaluationCreate,
)
from ...validation import brep_params, check_size, face_items, out_of_range
from ..deps import Services, ServicesDep, owner_of
from ..errors import problem_responses
from ..views import JSONBytes

router = APIRouter(tags=["evaluations"])


def _check(services: Services, body: EvaluationCreate, owner: str) -> tuple[dict, object]:
    """The evaluation's keyword arguments and the mesh's file; 422s naming the field."""
    mesh = services.store.get(body.mesh_id, owner=owner)
    if mesh is None:
        raise validation_problem([field_error(["mesh_id"], f"no mesh with id {body.mesh_id}")])
    n = mesh.triangles
    errors = []
    contacts, forbidden = brep_params(body, mesh, errors, field="contacts")
    errors += [out_of_range(path, face, n)
               for _, face, path in face_items(body.contacts, "contacts") if face >= n]
    errors += [out_of_range(["forbidden", "faces", k], face, n)
               for k, face in enumerate((body.forbidden.faces if body.forbidden else None) or [])
               if face >= n]
    if errors:
        raise validation_problem(errors)
    params = body.model_dump(mode="json", exclude={"mesh_id", "contacts", "optimise"})
    params["forbidden"] = forbidden
    # The job limits, for a "job" of as many movable contacts: the same size prediction.
    check_size({**params, "contacts": len(contacts), "fixed": []}, mesh, services.settings,
               services.store.geometry_path(body.mesh_id))
    if params.get("forbidden") is not None:
        # Empty kinds are left out, as for jobs: "cones: []" must not mean "no approach".
        # (A B-rep face index 0 is a value.)
        params["forbidden"] = {k: v for k, v in params["forbidden"].items()
                               if v is not None and v != [] and v != {}}
    return {**params, "contacts": contacts, "optimise": body.optimise}, \
        services.store.geometry_path(body.mesh_id)


@router.post(
    "/v1/evaluations",
    operation_id="createEvaluation",
    name="createEvaluation",
    response_model=Evaluation,
    responses=problem_responses("validation-error", "invalid-parameter", "snap-too-far",
                                "limit-exceeded", "multiple-bodies"),
)
async def create_evaluation(body: EvaluationCreate, request: Request,
                            services: ServicesDep) -> Response:
    """Evaluate a given fixture of 7 or more contacts on an uploaded mesh (synchronous).

    The answer says whether it is form closure (else ``certificate``: a twist no contact
    resists), its quality, the upper limit and ``quality_ratio``, the weakest twist, the
    ICRs around the given contacts at ``alpha`` with each region's ``area`` and
    ``max_move`` (how far its locator may move), and with ``optimise`` the fixture
    Algorithm 2 reaches from it. Checked against the same limits as a job.
    """
    owner = owner_of(request)
    kwargs, blob = await to_thread.run_sync(_check, services, body, owner)
    async with services.analysis_limiter:
        text, ms = await services.inspector.evaluate(blob, kwargs,
                                                     services.settings.max_triangles)
    return JSONBytes(text.encode(), headers={"Server-Timing": f"evaluate;dur={ms:.3f}"})
