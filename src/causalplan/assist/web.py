"""``causalplan serve``: the assistant's sessions in a small local web app (Starlette + Jinja2).

Server-rendered HTML (Jinja2 with autoescape on: every object, part, planner or LLM string is
escaped) and a few lines of plain JavaScript (keys y/n/s/d/u, buttons disabled while an answer is
sent, answers sent with ``fetch`` and the page *replaced*, so Back leaves the session instead of
stepping through copies of it; the working page's polling); no build step. Routes:

``GET /``                      start a session — what it is (a catalogue object, or an uploaded object
                               file) and what is wrong (its problem, or "assemble it"); planner, LLM,
                               causal model and seed folded under "Settings for researchers" — and
                               the list of stored sessions (every cell of a row links to it)
``POST /sessions``             start one, answering at once: checks the form (a bad object file, an
                               unknown object or causal model: the form again with the CLI's one-line
                               error), then builds the planner (and an ``llm:SPEC`` causal model) in the
                               background and redirects to the start's working page. The form's ``start``
                               token makes a second click (or the form sent again) the same start
``GET /starts/{token}``        the start's working page (what it does, the time so far), polling
                               ``/state``; once the session is stored, a redirect to it; if it failed,
                               the form again with the one-line error
``GET /starts/{token}/state``  JSON: working, on what, for how long; else where to go (``next``)
``GET /sessions/{id}``         the suggested action, why, the most likely causes as bars (each to its
                               share of 100 %), "Why this step?" in plain words and the details (the
                               paper's terms) in disclosures, the history, and the buttons Worked /
                               Did not work / Skip (not now) / Undo; while the planner works on the
                               step, a working page instead, which keeps the step just answered and
                               the answer on screen (:mod:`causalplan.assist.pool`)
``GET /sessions/{id}/state``   JSON: is the planner working on it, on what, for how long
``POST /sessions/{id}/answer`` ``answer`` = y | n | s | d | u, the page's ``revision`` and ``step``;
                               answers at once (the next step is planned in the background). The same
                               answer to the same step again (a double click) is not a second answer;
                               assembly's ``d`` while the causal model expects more connections asks
                               to confirm (``confirm=yes``)
``GET /healthz``               ``ok``

Sessions are the store's (:mod:`causalplan.assist.store`), so one started with ``causalplan
assist`` continues here and the other way round: each request reloads a session another process
wrote meanwhile (its revision changed), and an answer given on an outdated page is refused (the
page is shown as it is now). Planner steps — possibly slow LLM calls — and starts run in the
background, under one lock per session, so requests and other sessions are served meanwhile: on a
fixed number of threads with a bounded queue (full: 503 with ``Retry-After``), with a bounded number
of starts going at once per client address (429), the sessions kept in memory only while they are
used (:mod:`causalplan.assist.pool`). A session id longer than any is a 404 like any unknown one; a
client that leaves in the middle of its request is let go without a line in the log.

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
import secrets
from collections.abc import Callable, Collection, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlsplit

import jinja2
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.convertors import Convertor, register_url_convertor
from starlette.datastructures import Headers, UploadFile
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import ClientDisconnect, Request
from starlette.responses import HTMLResponse, JSONResponse, PlainTextResponse, RedirectResponse, Response
from starlette.routing import Route
from starlette.types import ASGIApp, Receive, Scope, Send

from causalplan.assist.loading import clean_objects_dirs, object_from_text
from causalplan.assist.pool import Busy, Job, SessionPool
from causalplan.assist.record import offered_again
from causalplan.assist.serving import ServeLimits
from causalplan.assist.session import AssistSession
from causalplan.assist.start import assist_planners, create_session, refuse_oracle
from causalplan.assist.store import AssistError, AssistStore, SessionChanged
from causalplan.assist.views import NOTICES, answered_lines, answered_twice, session_view
from causalplan.assist.words import STEP_ANSWERS
from causalplan.errors import BackendError, CausalplanError, ConfigError, TransientBackendError, did_you_mean, one_line
from causalplan.experiments.store import ReadOnlyStoreError
from causalplan.limits import MAX_INT, MAX_YAML_BYTES, short_list, whole_number
from causalplan.llm.backends.registry import spec_files
from causalplan.objects import EXPERT, Task, load_object
from causalplan.objects.loader import CATALOGUE
from causalplan.objects.sources import CAUSAL_MODEL_SPECS, looks_like_path, parse_causal_model_spec
from causalplan.redact import redact

_ENV = jinja2.Environment(
    loader=jinja2.PackageLoader("causalplan.assist", "templates"),
    autoescape=True,
    undefined=jinja2.StrictUndefined,
)
#: The host names a request may give when the app is served on a loopback address.
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")
#: Bytes of a request body: an object file and the form's few fields.
MAX_BODY_BYTES = MAX_YAML_BYTES + 64 * 1024
#: Content types of the page's forms.
FORM_TYPES = ("multipart/form-data", "application/x-www-form-urlencoded")
#: The start form's fields as a person first sees them (the researcher settings folded away at these values).
START_FORM = {"object": "wall_lamp", "task": "troubleshooting", "planner": "llm+hcm", "llm": "", "causal_model": EXPERT,
              "seed": ""}
#: The start form's token (one a rendering of the form: a second click sends the same one).
START_TOKEN = re.compile(r"[A-Za-z0-9_-]{16,64}")


class SessionIdConvertor(Convertor[int]):
    """A session id in a path (``/sessions/{id:session}``): the number its digits name or, longer than any
    id can be, one past the largest id (no session has it). Starlette's ``int`` convertor called ``int()``
    on any number of digits, and Python refuses 4,301 or more: a 500 with a traceback."""

    regex = "[0-9]+"

    def convert(self, value: str) -> int:
        digits = value.lstrip("0") or "0"
        return int(digits) if len(digits) <= len(str(MAX_INT)) else MAX_INT + 1

    def to_string(self, value: int) -> str:
        return str(value)


register_url_convertor("session", SessionIdConvertor())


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
    """Refuses, before any route runs, a request naming a host not served (DNS rebinding), a request with
    a body past those handled at once (503 with ``Retry-After``: :attr:`ServeLimits.bodies`; pages and
    their state are not counted, so a person can still read while slow uploads wait) and a body declared
    larger than :data:`MAX_BODY_BYTES` (before it is read, not after it was spooled). A client that goes
    away while its body is read is let go without a word: there is no one to answer, and a traceback
    each would let a client fill the log."""

    def __init__(self, app: ASGIApp, hosts: Sequence[str], limits: ServeLimits):
        self.app = app
        self.hosts = {h.lower() for h in hosts}
        self.limits = limits
        self.handling = 0  # requests with a body being handled (one event loop: no lock)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if scope["method"] in ("GET", "HEAD"):
            await self._guarded(scope, receive, send)
            return
        if self.handling >= self.limits.bodies:
            wait = str(self.limits.retry_after_s)
            await PlainTextResponse(f"the server is busy ({self.handling} requests at once); try again in {wait} s",
                                    status_code=503, headers={"Retry-After": wait})(scope, receive, send)
            return
        self.handling += 1
        try:
            await self._guarded(scope, receive, send)
        finally:
            self.handling -= 1

    async def _guarded(self, scope: Scope, receive: Receive, send: Send) -> None:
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
        except ClientDisconnect:
            pass


class _TooLarge(Exception):
    """A request body past :data:`MAX_BODY_BYTES` (raised while it is read, answered 413)."""


def check_form_files(llm: str, causal_model: str, folders: Sequence[Path], attached: Collection[str] = (), *,
                     obj: str = "", task: str = "") -> None:
    """Refuse a file the form's LLM spec or causal model would read outside ``folders`` (none: every
    file). A causal model is a built-in kind (expert, none, crowd…, llm:SPEC), a model ``attached`` to
    the object, a file (a path, or NAME:LINE), refused with the same message whether it exists or not
    (the form can neither read nor probe the server's disk, not even its working folder), or else an
    unknown name: the CLI's error (``obj`` ``task``: no causal model named …; use one of …)."""
    named: list[tuple[str, str]] = []
    if llm:
        named += [("llm", path) for path in spec_files(llm).values()]
    if causal_model:
        parsed = parse_causal_model_spec(causal_model)
        spec = causal_model.strip()
        if parsed.kind == "llm":
            named += [("causal_model", path) for path in spec_files(parsed.arg).values()]
        elif parsed.kind in ("file", "name") and spec not in attached:
            if not looks_like_path(spec) and not re.search(r":\d+$", spec):  # a name, whether a file has it or not
                raise ConfigError(
                    f"{obj}: no {task} causal model named {spec!r}{did_you_mean(spec, [*CAUSAL_MODEL_SPECS, *attached])}; "
                    f"use one of {', '.join(CAUSAL_MODEL_SPECS)} (attached to {obj}: {short_list(attached) or 'none'})"
                )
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


def _render(template: str, code: int = 200, **context: Any) -> HTMLResponse:
    # no-store: Back shows a page as it is now, not a copy from the browser's cache (a session answered since)
    return HTMLResponse(_ENV.get_template(template).render(**context), status_code=code,
                        headers={"Cache-Control": "no-store"})


def _failed(exc: CausalplanError, back: str | None = None) -> HTMLResponse:
    """A step that could not be made: the store refused the write (503), or the planner or its LLM
    backend failed (502: the message names it) — the session is as it was."""
    code = 503 if isinstance(exc, ReadOnlyStoreError) else 502
    return _render("error.html", code, message=redact(one_line(exc)), **({"back": back} if back else {}))


def _busy(exc: Busy, back: str | None = None) -> HTMLResponse:
    """Work the server cannot take now (:class:`~causalplan.assist.pool.Busy`): 503 or 429 with
    ``Retry-After``; the page loads itself again then (what was answered is stored)."""
    page = _render("error.html", exc.status, message=str(exc), refresh=exc.retry_after, **({"back": back} if back else {}))
    page.headers["Retry-After"] = str(exc.retry_after)
    return page


def _client(request: Request) -> str:
    """The client's address (its starts at once are bounded); behind a proxy every client is the proxy."""
    return request.client.host if request.client else ""


def _past_any_id(request: Request) -> HTMLResponse | None:
    """The 404 of a session id larger than any (:class:`SessionIdConvertor`), naming it shortened; else None."""
    if request.path_params["id"] <= MAX_INT:
        return None
    digits = request.url.path.split("/")[2]
    shown = digits if len(digits) <= 24 else f"{digits[:20]}… ({len(digits):,} digits)"
    return _render("error.html", 404, message=f"no session {shown}: session ids go up to {MAX_INT:,}", back="/",
                   back_label="Back to the start page")


def _is_form(request: Request) -> bool:
    return request.headers.get("content-type", "").split(";")[0].strip().lower() in FORM_TYPES


def _not_a_form() -> HTMLResponse:
    return _render("error.html", 415, message=f"send the page's form ({' or '.join(FORM_TYPES)})")


def _catalogue() -> list[tuple[str, str, str]]:
    """The catalogue as the start page offers it: name, display name, the troubleshooting problem in its words."""
    return [(name, obj.display_name, obj.problem) for name in CATALOGUE for obj in [load_object(name)]]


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
    catalogue = await run_in_threadpool(_catalogue)
    form = form or dict(START_FORM)
    problems = {name: problem for name, _, problem in catalogue}
    settings = [k for k in ("planner", "llm", "causal_model", "seed") if form.get(k, "") not in ("", START_FORM[k])]
    return _render(
        "index.html", code, sessions=rows, catalogue=catalogue, problem=problems.get(form.get("object", ""), ""),
        planners=assist_planners(), error=error, form=form, settings_open=bool(settings),
        store=_store_hint(pool), start=secrets.token_urlsafe(18),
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
        token = str(form.get("start") or "").strip() or secrets.token_urlsafe(18)  # none: a form of before
        if not START_TOKEN.fullmatch(token):
            return await _index(request, "the form's start token is not one this page gives; reload the page",
                                fields, 400)
        if pool.start_job(token) is not None:  # a second click: the first one's start
            return RedirectResponse(f"/starts/{token}", status_code=303)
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

    def check() -> Callable[[Callable[[str], None]], AssistSession]:
        """Everything quick to check (the form's errors come at once); returns what makes the session."""
        if fields["task"] not in [str(t) for t in Task]:
            raise AssistError(f"unknown task {fields['task']!r}; choose assembly or troubleshooting")
        seed = whole_number(fields["seed"], "seed") if fields["seed"] else None
        options = {"llm": fields["llm"]} if fields["llm"] else {}
        planner = fields["planner"] or START_FORM["planner"]
        refuse_oracle(planner)
        causal_model = fields["causal_model"] or EXPERT
        if text is None and fields["object"] not in CATALOGUE:
            raise AssistError(f"unknown object {fields['object'][:64]!r}: choose one of the catalogue or upload an object file")
        obj = object_from_text(text, filename) if text is not None else load_object(fields["object"])
        check_form_files(fields["llm"], causal_model, folders, attached=obj.causal_models.get(Task(fields["task"]), {}),
                         obj=obj.name, task=fields["task"])
        parse_causal_model_spec(causal_model)

        def make(say: Callable[[str], None]) -> AssistSession:  # the slow part: in the background
            return create_session(pool.store, obj, fields["task"], planner, options, causal_model, seed,
                                  object_text=text, object_source=filename if text is not None else None, say=say,
                                  data_dir=request.app.state.data_dir)

        return make

    try:
        make = await run_in_threadpool(check)
    except CausalplanError as exc:
        return await _index(request, redact(one_line(exc)), fields, 400)
    try:
        pool.start(token, "Starting the session", fields, make, client=_client(request))
    except Busy as exc:
        page = await _index(request, str(exc), fields, exc.status)
        page.headers["Retry-After"] = str(exc.retry_after)
        return page
    return RedirectResponse(f"/starts/{token}", status_code=303)


async def start_page(request: Request) -> Response:
    """A start's working page; its session once stored; the form again with the error if it failed."""
    pool: SessionPool = request.app.state.pool
    token = request.path_params["token"]
    job = pool.start_job(token)
    if job is None:
        return _render("error.html", 404, message="no such start of a session (the server may have been restarted)",
                       back="/", back_label="Back to the start page")
    if not job.done.is_set():
        return _render("working.html", title="New session", what=redact(job.shown), elapsed=job.elapsed,
                       note=start_note(job.fields), answered=())
    if job.error is not None:
        return await _index(request, redact(one_line(job.error)), job.fields, _start_failure_code(job.error))
    return RedirectResponse(f"/sessions/{job.session_id}", status_code=303)


def start_note(fields: dict[str, str]) -> str:
    """What the start's working page says is being done: the planner loaded, and an ``llm:`` causal
    model asked for first only when the form asked for one."""
    try:
        elicited = parse_causal_model_spec(fields.get("causal_model") or EXPERT).kind == "llm"
    except CausalplanError:
        elicited = False
    doing = ("an LLM is asked for the causal model, then the planner is loaded" if elicited
             else "the planner is loaded")
    return f"The session is being set up ({doing}). This page updates by itself; reloading it is safe."


def _start_failure_code(exc: CausalplanError) -> int:
    """400 for what the form asked for, 502 for a failing LLM backend, 503 for a store that refuses writes."""
    if isinstance(exc, ReadOnlyStoreError):
        return 503
    return 502 if isinstance(exc, BackendError | TransientBackendError) else 400


async def start_state(request: Request) -> Response:
    """``{"working": true, "what": …, "elapsed": …}`` while the session is being started, else
    ``{"working": false, "next": URL}`` (its session, or the start's page with its error)."""
    pool: SessionPool = request.app.state.pool
    token = request.path_params["token"]
    job = pool.start_job(token)
    if job is not None and not job.done.is_set():
        return JSONResponse({"working": True, "what": redact(job.shown), "elapsed": round(job.elapsed, 1)},
                            headers={"Cache-Control": "no-store"})
    session_id = job.session_id if job is not None and job.error is None else None
    return JSONResponse({"working": False, "next": f"/sessions/{session_id}" if session_id else f"/starts/{token}"},
                        headers={"Cache-Control": "no-store"})


def _store_hint(pool: SessionPool) -> str:
    return redact(pool.store.url.removeprefix("sqlite:///"))


async def show(request: Request) -> Response:
    """The session's step — or, while the planner works on it, a working page that polls ``/state``."""
    pool: SessionPool = request.app.state.pool
    if (unknown := _past_any_id(request)) is not None:
        return unknown
    session_id: int = request.path_params["id"]
    notice = NOTICES.get(request.query_params.get("notice", ""))
    confirm = request.query_params.get("confirm") == "d"
    job = pool.job(session_id)
    if job is not None and not job.done.is_set():
        return _working(session_id, job)
    error = pool.collect(session_id)
    if error is not None:  # shown once; a reload plans again
        return _failed(error, back=f"/sessions/{session_id}")
    try:
        job = await run_in_threadpool(pool.plan_next, session_id)
    except Busy as exc:
        return _busy(exc)
    except AssistError as exc:
        return _render("error.html", 404, message=one_line(exc))
    except CausalplanError as exc:
        return _failed(exc)
    if job is not None:
        return _working(session_id, job)
    store = _store_hint(pool)
    try:
        view = await run_in_threadpool(pool.run, session_id, lambda s: session_view(s, store, notice, confirm))
    except SessionChanged:
        return RedirectResponse(f"/sessions/{session_id}?notice=changed", status_code=303)
    except AssistError as exc:
        return _render("error.html", 404, message=one_line(exc))
    except CausalplanError as exc:  # a failing LLM backend, a read-only store
        return _failed(exc)
    return _render("session.html", **view)


def _working(session_id: int, job: Job) -> HTMLResponse:
    """The working page of a session's step: the step just answered and the answer stay on screen, with
    the live line of the planner's work."""
    return _render("working.html", title=f"Session {session_id}", what=job.shown, elapsed=job.elapsed,
                   answered=job.answered,
                   note="The planner is working on the next step (an LLM call can take a while). "
                        "This page updates by itself; reloading it is safe.")


async def state(request: Request) -> Response:
    """``{"working": true, "what": "Planning step 2", "elapsed": 3.2}`` while the planner works, else
    ``{"working": false}`` (the working page then loads the step)."""
    pool: SessionPool = request.app.state.pool
    job = pool.job(request.path_params["id"])
    if job is not None and not job.done.is_set():
        return JSONResponse({"working": True, "what": job.shown, "elapsed": round(job.elapsed, 1)},
                            headers={"Cache-Control": "no-store"})
    return JSONResponse({"working": False}, headers={"Cache-Control": "no-store"})


async def answer(request: Request) -> Response:
    if not _same_origin(request):
        return PlainTextResponse("cross-site request refused", status_code=403)
    if not _is_form(request):
        return _not_a_form()
    pool: SessionPool = request.app.state.pool
    if (unknown := _past_any_id(request)) is not None:
        return unknown
    session_id: int = request.path_params["id"]
    async with request.form(max_files=0, max_fields=8) as form:
        key = str(form.get("answer") or "")
        revision_text = str(form.get("revision") or "")
        confirmed = str(form.get("confirm") or "") == "yes"
        step_text = str(form.get("step") or "")
    if key not in (*STEP_ANSWERS, "u"):
        allowed = ", ".join((*STEP_ANSWERS, "u"))
        return _render("error.html", 400, message=f"{key[:20]!r} is not an answer; use one of {allowed}")
    try:  # the page's revision: an answer is for the suggestion that page showed, so it is required
        revision = whole_number(revision_text, "the form's revision")
    except ConfigError as exc:
        return _render("error.html", 400, message=f"{one_line(exc)}; reload the session's page")
    page = f"/sessions/{session_id}"

    def act(s: AssistSession) -> tuple[str | None, tuple[str, ...]]:
        if answered_twice(s, key, step_text):
            return "?notice=twice", ()  # a double click, or the form sent again: the first one counted
        if key == "d" and s.task is Task.ASSEMBLY and not confirmed and s.revision == revision and s.expected_left():
            return "?confirm=d", ()  # the causal model expects more connections: ask first
        again = s.pending is not None and offered_again(s.pending.info)
        s.answer(key, revision=revision)
        return None, tuple(answered_lines(s, key, again))

    try:
        query, answered = await run_in_threadpool(pool.run, session_id, act)
    except SessionChanged:
        return RedirectResponse(f"{page}?notice=changed", status_code=303)
    except AssistError as exc:
        if "no session" in str(exc):
            return _render("error.html", 404, message=one_line(exc))
        return _render("error.html", 409, message=one_line(exc), back=page)
    except CausalplanError as exc:
        return _failed(exc, back=page)
    if query is None:
        try:
            await run_in_threadpool(pool.plan_next, session_id, answered)
        except Busy:  # the answer is stored; the session's page says the server is busy and tries again
            pass
    return RedirectResponse(page + (query or ""), status_code=303)


async def not_found(request: Request, exc: Exception) -> Response:
    code = exc.status_code if isinstance(exc, HTTPException) else 404
    what = "no such page" if code == 404 else f"{code}: {getattr(exc, 'detail', '')}"
    return _render("error.html", code, message=f"{what}: {quote(request.url.path)[:120]}", back="/",
                   back_label="Back to the start page")


async def healthz(request: Request) -> Response:
    return PlainTextResponse("ok")


def create_app(store: AssistStore | str, *, hosts: Sequence[str] = LOOPBACK_HOSTS,
               files: Sequence[str | Path] = (), data_dir: str | Path | None = None,
               limits: ServeLimits | None = None) -> Starlette:
    """The web app serving the sessions of ``store`` (an :class:`AssistStore`, a path or a URL).

    ``hosts``: the Host header names served (:func:`served_hosts`; ``"*"``: any). ``files``: folders
    whose files the form may name (LLM specs, causal models); none by default. ``data_dir``: the folder
    of Basu et al.'s causal-model files (``serve --data-dir``). ``limits``: the work, the starts of a
    client and the sessions kept in memory (:class:`~causalplan.assist.serving.ServeLimits`)."""
    st = store if isinstance(store, AssistStore) else AssistStore(store)
    clean_objects_dirs()  # uploads' temporary folders left by servers that were killed
    limits = limits or ServeLimits()
    app = Starlette(middleware=[Middleware(_Guard, hosts=tuple(hosts), limits=limits)], routes=[
        Route("/", index, methods=["GET"]),
        Route("/sessions", create, methods=["POST"]),
        Route("/sessions/{id:session}", show, methods=["GET"]),
        Route("/sessions/{id:session}/state", state, methods=["GET"]),
        Route("/sessions/{id:session}/answer", answer, methods=["POST"]),
        Route("/starts/{token}", start_page, methods=["GET"]),
        Route("/starts/{token}/state", start_state, methods=["GET"]),
        Route("/healthz", healthz, methods=["GET"]),
    ], exception_handlers={404: not_found, 405: not_found})
    app.state.pool = SessionPool(st, limits)
    app.state.files = [Path(f) for f in files]
    app.state.data_dir = data_dir
    return app
