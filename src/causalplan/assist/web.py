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
lock per session, so other sessions are served meanwhile.

What a page on another site could do is refused: a POST from another ``Origin`` (403), and a
request naming another host than those served (400: a DNS-rebinding page names its own host;
the loopback names, and the ``--host`` given). The form reads **no file of the server** unless
``serve --files DIR`` allows a folder: an LLM spec naming a file (``scripted:FILE``,
``gguf:PATH``, ``PATH.gguf``) or a causal model that is a file (``FILE``, ``FILE:LINE``,
``llm:SPEC`` with a file) is refused with the same message whether or not the file exists, so
the form can neither read nor probe the server's files. Uploaded object files are read from
the request, never from the server's disk.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import urlsplit

import jinja2
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import Headers, UploadFile
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import HTMLResponse, PlainTextResponse, RedirectResponse, Response
from starlette.routing import Route
from starlette.types import ASGIApp, Receive, Scope, Send

from causalplan.assist.session import (
    KEYS,
    STEP_ANSWERS,
    AssistSession,
    assist_planners,
    clean_objects_dirs,
    create_session,
    object_from_text,
    plain_action,
    question,
)
from causalplan.assist.store import AssistError, AssistStore, SessionChanged
from causalplan.errors import CausalplanError, ConfigError, one_line
from causalplan.experiments.store import ReadOnlyStoreError
from causalplan.limits import MAX_YAML_BYTES, whole_number
from causalplan.llm.backends.registry import spec_files
from causalplan.objects import EXPERT, Task, load_object
from causalplan.objects.loader import CATALOGUE
from causalplan.objects.sources import parse_causal_model_spec
from causalplan.redact import redact

T = TypeVar("T")

_ENV = jinja2.Environment(
    loader=jinja2.PackageLoader("causalplan.assist", "templates"),
    autoescape=True,
    undefined=jinja2.StrictUndefined,
)
#: How many attributes the belief chart shows.
BARS = 8
#: The host names a request may give when the app is served on a loopback address.
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")
#: Bytes of a request body: an object file and the form's few fields.
MAX_BODY_BYTES = MAX_YAML_BYTES + 64 * 1024
#: Content types of the page's forms.
FORM_TYPES = ("multipart/form-data", "application/x-www-form-urlencoded")


def served_hosts(host: str, allowed: Sequence[str] = ()) -> tuple[str, ...]:
    """The Host header names :func:`create_app` accepts when bound to ``host``: the loopback names,
    ``host`` itself and the ``allowed`` names (``serve --allow-host``); bound to every interface
    (``0.0.0.0``, ``::``) without ``allowed`` names, any name."""
    names = [f"[{h}]" if ":" in h and not h.startswith("[") else h.lower() for h in allowed]
    if host in ("0.0.0.0", "::", ""):
        return tuple(dict.fromkeys((*LOOPBACK_HOSTS, *names))) if names else ("*",)
    return tuple(dict.fromkeys((*LOOPBACK_HOSTS, f"[{host}]" if ":" in host else host.lower(), *names)))


def _host_name(header: str) -> str:
    """The host of a Host header, without its port (``[::1]:8000`` → ``[::1]``)."""
    h = header.strip().lower()
    if h.startswith("["):
        return h[: h.find("]") + 1] if "]" in h else ""
    return h.rpartition(":")[0] if h.count(":") == 1 else h


class _Guard:
    """Refuses, before any route runs, a request naming a host not served (DNS rebinding) and a body
    declared larger than :data:`MAX_BODY_BYTES` (before it is read, not after it was spooled)."""

    def __init__(self, app: ASGIApp, hosts: Sequence[str]):
        self.app = app
        self.hosts = {h.lower() for h in hosts}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            headers = Headers(scope=scope)
            host = _host_name(headers.get("host", ""))
            if "*" not in self.hosts and host not in self.hosts:
                served = ", ".join(sorted(self.hosts))
                await PlainTextResponse(f"host {host[:80]!r} is not served here (serving {served})",
                                        status_code=400)(scope, receive, send)
                return
            length = headers.get("content-length", "")
            too_large = PlainTextResponse(f"request larger than {MAX_BODY_BYTES:,} bytes", status_code=413)
            if length.isascii() and length.isdigit() and int(length) > MAX_BODY_BYTES:
                await too_large(scope, receive, send)
                return
            seen = 0

            async def counted() -> Any:  # a chunked body has no Content-Length: count what arrives
                nonlocal seen
                message = await receive()
                seen += len(message.get("body", b"")) if message.get("type") == "http.request" else 0
                if seen > MAX_BODY_BYTES:
                    raise _TooLarge
                return message

            try:
                await self.app(scope, counted, send)
            except _TooLarge:
                await too_large(scope, receive, send)
            return
        await self.app(scope, receive, send)


class _TooLarge(Exception):
    """A request body past :data:`MAX_BODY_BYTES` (raised while it is read, answered 413)."""


def check_form_files(llm: str, causal_model: str, folders: Sequence[Path], attached: Collection[str] = ()) -> None:
    """Refuse a file the form's LLM spec or causal model would read outside ``folders`` (none: every
    file). A causal model is a built-in kind (expert, none, crowd…, llm:SPEC), a model ``attached`` to
    the object, or else a file: refused with the same message whether it exists or not (the form can
    neither read nor probe the server's disk, not even its working folder)."""
    named: list[tuple[str, str]] = []
    if llm:
        named += [("llm", path) for path in spec_files(llm).values()]
    if causal_model:
        parsed = parse_causal_model_spec(causal_model)
        if parsed.kind == "llm":
            named += [("causal_model", path) for path in spec_files(parsed.arg).values()]
        elif parsed.kind in ("file", "name") and causal_model.strip() not in attached:
            named.append(("causal_model", parsed.arg if parsed.kind == "file" else re.sub(r":\d+$", "", parsed.arg)))
    roots = [f.expanduser().resolve() for f in folders]
    for field, path in named:
        try:
            where: Path | None = Path(path).expanduser().resolve()
        except (RuntimeError, OSError):  # ~nosuchuser, a symlink loop, a name too long: no file of an allowed folder
            where = None
        if where is None or not any(where.is_relative_to(root) for root in roots):
            allowed = f"the files in {', '.join(map(str, roots))}" if roots else "no file of the server"
            raise ConfigError(
                f"{field}: {path[:80]!r}: this web app reads {allowed} "
                "(`causalplan serve --files DIR` allows a folder; object files can be uploaded)"
            )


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
        if session_id not in self._sessions and self.store.revision(session_id) is None:
            self.store.session(session_id)  # AssistError "no session": no lock kept for an unknown id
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


def _failed(exc: CausalplanError, back: str | None = None) -> HTMLResponse:
    """A step that could not be made: the store refused the write (503), or the planner or its LLM
    backend failed (502: the message names it) — the session is as it was."""
    code = 503 if isinstance(exc, ReadOnlyStoreError) else 502
    return _render("error.html", code, message=redact(one_line(exc)), **({"back": back} if back else {}))


def _is_form(request: Request) -> bool:
    return request.headers.get("content-type", "").split(";")[0].strip().lower() in FORM_TYPES


def _not_a_form() -> HTMLResponse:
    return _render("error.html", 415, message=f"send the page's form ({' or '.join(FORM_TYPES)})")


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
    if not _is_form(request):
        return _not_a_form()
    pool: SessionPool = request.app.state.pool
    folders: list[Path] = request.app.state.files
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
        seed = whole_number(fields["seed"], "seed") if fields["seed"] else None
        options = {"llm": fields["llm"]} if fields["llm"] else {}
        planner = fields["planner"] or "llm+hcm"
        causal_model = fields["causal_model"] or EXPERT
        if text is None and fields["object"] not in CATALOGUE:
            raise AssistError(f"unknown object {fields['object'][:64]!r}: choose one of the catalogue or upload an object file")
        obj = object_from_text(text, filename) if text is not None else load_object(fields["object"])
        check_form_files(fields["llm"], causal_model, folders, attached=obj.causal_models.get(Task(fields["task"]), {}))
        return create_session(pool.store, obj, fields["task"], planner, options, causal_model, seed,
                              object_text=text, object_source=filename if text is not None else None)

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
    except CausalplanError as exc:  # a failing LLM backend, a read-only store
        return _failed(exc)
    return _render("session.html", **view)


async def answer(request: Request) -> Response:
    if not _same_origin(request):
        return PlainTextResponse("cross-site request refused", status_code=403)
    if not _is_form(request):
        return _not_a_form()
    pool: SessionPool = request.app.state.pool
    session_id = int(request.path_params["id"])
    async with request.form(max_files=0, max_fields=5) as form:
        key = str(form.get("answer") or "")
        revision_text = str(form.get("revision") or "")
    if key not in (*STEP_ANSWERS, "u"):
        allowed = ", ".join(k for k in KEYS if k not in "wq")
        return _render("error.html", 400, message=f"{key[:20]!r} is not an answer; use one of {allowed}")
    try:  # the page's revision: an answer is for the suggestion that page showed, so it is required
        revision = whole_number(revision_text, "the form's revision")
    except ConfigError as exc:
        return _render("error.html", 400, message=f"{one_line(exc)}; reload the session's page")
    try:
        await run_in_threadpool(pool.run, session_id, lambda s: s.answer(key, revision=revision))
    except SessionChanged:
        return RedirectResponse(f"/sessions/{session_id}?notice=changed", status_code=303)
    except AssistError as exc:
        if "no session" in str(exc):
            return _render("error.html", 404, message=one_line(exc))
        return _render("error.html", 409, message=one_line(exc), back=f"/sessions/{session_id}")
    except CausalplanError as exc:
        return _failed(exc, back=f"/sessions/{session_id}")
    return RedirectResponse(f"/sessions/{session_id}", status_code=303)


async def healthz(request: Request) -> Response:
    return PlainTextResponse("ok")


def create_app(store: AssistStore | str, *, hosts: Sequence[str] = LOOPBACK_HOSTS,
               files: Sequence[str | Path] = ()) -> Starlette:
    """The web app serving the sessions of ``store`` (an :class:`AssistStore`, a path or a URL).

    ``hosts``: the Host header names served (:func:`served_hosts`; ``"*"``: any). ``files``: folders
    whose files the form may name (LLM specs, causal models); none by default."""
    st = store if isinstance(store, AssistStore) else AssistStore(store)
    clean_objects_dirs()  # uploads' temporary folders left by servers that were killed
    app = Starlette(middleware=[Middleware(_Guard, hosts=tuple(hosts))], routes=[
        Route("/", index, methods=["GET"]),
        Route("/sessions", create, methods=["POST"]),
        Route("/sessions/{id:int}", show, methods=["GET"]),
        Route("/sessions/{id:int}/answer", answer, methods=["POST"]),
        Route("/healthz", healthz, methods=["GET"]),
    ])
    app.state.pool = SessionPool(st)
    app.state.files = [Path(f) for f in files]
    return app
