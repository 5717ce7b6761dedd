"""``causalplan serve``: the assistant's sessions in a small local web app (Starlette + Jinja2).

Server-rendered HTML (Jinja2 with autoescape on: every object, part, planner or LLM string is
escaped), a few lines of plain JavaScript that only disable the buttons while a step is being
sent; no build step. Routes:

``GET /``                      start a session (catalogue object or uploaded object file, task,
                               planner, LLM, causal model, seed) and the list of stored sessions
``POST /sessions``             create one, then redirect to its page (a bad object file: the form
                               again with the CLI's one-line error)
``GET /sessions/{id}``         the suggested action, the reason, the belief of the top attributes as
                               bars, the history, and the buttons Worked / Did not work / Skip / Undo
``POST /sessions/{id}/answer`` ``answer`` = y | n | s | d | u and the page's ``revision``
``GET /healthz``               ``ok``

Sessions are the store's (:mod:`causalplan.assist.store`), so one started with ``causalplan
assist`` continues here and the other way round: each request reloads a session another process
wrote meanwhile (its revision changed), and an answer given on an outdated page is refused (the
page is shown as it is now). Planner steps — possibly slow LLM calls — run in a thread pool, one
lock per session, so other sessions are served meanwhile. Cross-site POSTs (another ``Origin``)
are refused.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, TypeVar
from urllib.parse import urlsplit

import jinja2
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.requests import Request
from starlette.responses import HTMLResponse, PlainTextResponse, RedirectResponse, Response
from starlette.routing import Route

from causalplan.assist.session import (
    KEYS,
    STEP_ANSWERS,
    AssistSession,
    assist_planners,
    create_session,
    object_from_text,
    plain_action,
    question,
)
from causalplan.assist.store import AssistError, AssistStore, SessionChanged
from causalplan.errors import CausalplanError, one_line
from causalplan.limits import MAX_YAML_BYTES
from causalplan.objects import EXPERT, Task, load_object
from causalplan.objects.loader import CATALOGUE
from causalplan.redact import redact

T = TypeVar("T")

_ENV = jinja2.Environment(
    loader=jinja2.PackageLoader("causalplan.assist", "templates"),
    autoescape=True,
    undefined=jinja2.StrictUndefined,
)
#: How many attributes the belief chart shows.
BARS = 8


class SessionPool:
    """The sessions being served: loaded on first use, one lock each (steps run in worker threads)."""

    def __init__(self, store: AssistStore):
        self.store = store
        self._sessions: dict[int, AssistSession] = {}
        self._locks: dict[int, threading.Lock] = {}
        self._guard = threading.Lock()

    def _lock(self, session_id: int) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(session_id, threading.Lock())

    def run(self, session_id: int, fn: Callable[[AssistSession], T]) -> T:
        """``fn(session)`` under the session's lock, the session brought up to date with the store first."""
        with self._lock(session_id):
            session = self._sessions.get(session_id)
            if session is None:
                session = AssistSession(self.store, session_id)
                self._sessions[session_id] = session
            else:
                session.refresh()
            return fn(session)

    def add(self, session: AssistSession) -> None:
        with self._lock(session.id):
            self._sessions[session.id] = session


def _render(template: str, code: int = 200, **context: Any) -> HTMLResponse:
    return HTMLResponse(_ENV.get_template(template).render(**context), status_code=code)


def _catalogue() -> list[tuple[str, str]]:
    return [(name, load_object(name).display_name) for name in CATALOGUE]


def _view(session: AssistSession, notice: str | None = None) -> dict[str, Any]:
    """What the session page shows (computed under the session's lock; may ask the planner)."""
    decision = session.suggest()
    top = session.top_belief(BARS)
    peak = max((v for _, v in top), default=1.0) or 1.0
    return {
        "id": session.id,
        "object": session.obj.display_name,
        "object_name": session.obj.name,
        "task": str(session.task),
        "problem": session.obj.problem if session.task is Task.TROUBLESHOOTING else None,
        "planner": session.row.planner,
        "causal_model": session.hcm.name,
        "seed": session.row.seed,
        "status": session.status,
        "revision": session.revision,
        "step_number": session.n_answered + 1,
        "suggestion": plain_action(decision.action) if decision is not None else None,
        "action": str(decision.action) if decision is not None else None,
        "question": question(session.task),
        "reason": session.reason(belief=False) if decision is not None else [],
        "explain": session.explain() if decision is not None else [],
        "bars": [(label, value, 100.0 * value / peak) for label, value in top],
        "history": session.history(),
        "summary": session.summary(),
        "assembly": session.task is Task.ASSEMBLY,
        "can_undo": any(s.answer != "auto" for s in session.steps),
        "notice": notice,
    }


def _same_origin(request: Request) -> bool:
    origin = request.headers.get("origin")
    if not origin or origin == "null":
        return origin is None
    return urlsplit(origin).netloc == request.headers.get("host", "")


async def index(request: Request) -> Response:
    return await _index(request)


async def _index(request: Request, error: str | None = None, form: dict[str, str] | None = None,
                 code: int = 200) -> Response:
    pool: SessionPool = request.app.state.pool
    rows = await run_in_threadpool(pool.store.sessions)
    return _render(
        "index.html", code, sessions=rows, catalogue=await run_in_threadpool(_catalogue),
        planners=assist_planners(), tasks=[str(t) for t in Task], error=error,
        form=form or {"object": "wall_lamp", "task": "troubleshooting", "planner": "llm+hcm", "llm": "",
                      "causal_model": EXPERT, "seed": ""},
        store=redact(pool.store.url.removeprefix("sqlite:///")),
    )


async def create(request: Request) -> Response:
    if not _same_origin(request):
        return PlainTextResponse("cross-site request refused", status_code=403)
    pool: SessionPool = request.app.state.pool
    async with request.form(max_files=1, max_fields=20, max_part_size=MAX_YAML_BYTES + 1) as form:
        fields = {k: str(form.get(k) or "").strip() for k in ("object", "task", "planner", "llm", "causal_model", "seed")}
        upload = form.get("object_file")
        text: str | None = None
        filename = ""
        if isinstance(upload, UploadFile) and upload.filename:
            filename = upload.filename
            data = await upload.read(MAX_YAML_BYTES + 1)
            if len(data) > MAX_YAML_BYTES:
                return await _index(request, f"{filename}: larger than {MAX_YAML_BYTES:,} bytes", fields, 400)
            try:
                text = data.decode("utf-8")
            except UnicodeDecodeError as exc:
                return await _index(request, f"{filename}: not UTF-8 text (byte {exc.start})", fields, 400)

    def make() -> AssistSession:
        if fields["task"] not in [str(t) for t in Task]:
            raise AssistError(f"unknown task {fields['task']!r}; choose assembly or troubleshooting")
        seed = None
        if fields["seed"]:
            if not fields["seed"].isdigit():
                raise AssistError(f"seed {fields['seed']!r} is not a whole number ≥ 0")
            seed = int(fields["seed"])
        options = {"llm": fields["llm"]} if fields["llm"] else {}
        planner = fields["planner"] or "llm+hcm"
        causal_model = fields["causal_model"] or EXPERT
        if text is not None:
            obj = object_from_text(text, filename)
            return create_session(pool.store, obj, fields["task"], planner, options, causal_model, seed,
                                  object_text=text, object_source=filename)
        if fields["object"] not in CATALOGUE:
            raise AssistError(f"unknown object {fields['object'][:64]!r}: choose one of the catalogue or upload an object file")
        return create_session(pool.store, fields["object"], fields["task"], planner, options, causal_model, seed)

    try:
        session = await run_in_threadpool(make)
    except CausalplanError as exc:
        return await _index(request, redact(one_line(exc)), fields, 400)
    pool.add(session)
    return RedirectResponse(f"/sessions/{session.id}", status_code=303)


async def show(request: Request) -> Response:
    pool: SessionPool = request.app.state.pool
    session_id = int(request.path_params["id"])
    notice = {"changed": "The session was changed elsewhere; this is how it is now."}.get(
        request.query_params.get("notice", ""))
    try:
        view = await run_in_threadpool(pool.run, session_id, lambda s: _view(s, notice))
    except SessionChanged:
        return RedirectResponse(f"/sessions/{session_id}?notice=changed", status_code=303)
    except AssistError as exc:
        return _render("error.html", 404, message=one_line(exc))
    except CausalplanError as exc:  # a failing LLM backend, say
        return _render("error.html", 500, message=redact(one_line(exc)))
    return _render("session.html", **view)


async def answer(request: Request) -> Response:
    if not _same_origin(request):
        return PlainTextResponse("cross-site request refused", status_code=403)
    pool: SessionPool = request.app.state.pool
    session_id = int(request.path_params["id"])
    async with request.form(max_files=0, max_fields=5) as form:
        key = str(form.get("answer") or "")
        revision_text = str(form.get("revision") or "")
    if key not in (*STEP_ANSWERS, "u"):
        allowed = ", ".join(k for k in KEYS if k not in "wq")
        return _render("error.html", 400, message=f"{key[:20]!r} is not an answer; use one of {allowed}")
    revision = int(revision_text) if revision_text.isdigit() else None
    try:
        await run_in_threadpool(pool.run, session_id, lambda s: s.answer(key, revision=revision))
    except SessionChanged:
        return RedirectResponse(f"/sessions/{session_id}?notice=changed", status_code=303)
    except AssistError as exc:
        if "no session" in str(exc):
            return _render("error.html", 404, message=one_line(exc))
        return _render("error.html", 409, message=one_line(exc), back=f"/sessions/{session_id}")
    except CausalplanError as exc:
        return _render("error.html", 500, message=redact(one_line(exc)), back=f"/sessions/{session_id}")
    return RedirectResponse(f"/sessions/{session_id}", status_code=303)


async def healthz(request: Request) -> Response:
    return PlainTextResponse("ok")


def create_app(store: AssistStore | str) -> Starlette:
    """The web app serving the sessions of ``store`` (an :class:`AssistStore`, a path or a URL)."""
    st = store if isinstance(store, AssistStore) else AssistStore(store)
    app = Starlette(routes=[
        Route("/", index, methods=["GET"]),
        Route("/sessions", create, methods=["POST"]),
        Route("/sessions/{id:int}", show, methods=["GET"]),
        Route("/sessions/{id:int}/answer", answer, methods=["POST"]),
        Route("/healthz", healthz, methods=["GET"]),
    ])
    app.state.pool = SessionPool(st)
    return app
