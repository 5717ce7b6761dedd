"""`causalplan assist` (a planner helping a person, in the terminal) and `causalplan serve` (the same in a browser).

    causalplan assist --object wall_lamp --task troubleshooting --planner greedy
    causalplan assist --object my_lamp.yaml --task troubleshooting --llm openai:gpt-4o
    causalplan assist --list
    causalplan assist --resume 3 --answers n,y
    causalplan serve --port 8000

The rules of a session (answers, rewards, skip, undo) are in :mod:`causalplan.assist.session`.
"""

from __future__ import annotations

import ipaddress
import socket
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

import typer

from causalplan.assist.serving import ServeLimits
from causalplan.cli.application import app
from causalplan.cli.option_args import DATA_DIR_HELP
from causalplan.cli.working import Working, take_early
from causalplan.errors import ConfigError, plural
from causalplan.limits import MAX_INT
from causalplan.objects import EXPERT, Task
from causalplan.untrusted import printable

if TYPE_CHECKING:
    from causalplan.assist.session import AssistSession
    from causalplan.assist.store import AssistStore

DEFAULT_PLANNER = "llm+hcm"
#: The defaults of ``serve``'s limits (their declaration: :class:`causalplan.assist.serving.ServeLimits`).
_LIMITS = ServeLimits()


def _missing_file(store: str) -> bool:
    """True for a store given as a file path (not a URL) that does not exist."""
    from pathlib import Path

    return "://" not in store and not Path(store).expanduser().exists()


def _store(path: str | None) -> AssistStore:
    from causalplan.assist.store import AssistStore, default_store_path

    target = path or str(default_store_path())
    try:
        return AssistStore(target)
    except OSError as exc:
        raise ConfigError(f"--store {target}: cannot create the results store there ({exc.strerror or exc})") from None


class Answers:
    """Where the person's answers come from: ``--answers`` (echoed), else stdin (a terminal or lines)."""

    def __init__(self, scripted: str | None, read: Callable[[str], str] = input):
        self.scripted = [a.strip() for a in scripted.split(",")] if scripted is not None else None
        self._read = read

    def ask(self, prompt: str) -> str | None:
        """One line, or None at the end of the answers (EOF, Ctrl-D)."""
        if self.scripted is not None:
            if not self.scripted:
                typer.echo(prompt)
                return None
            answer = self.scripted.pop(0)
            typer.echo(f"{prompt}{answer}")
            return answer
        try:
            line = self._read(prompt)
        except EOFError:
            typer.echo("")
            return None
        if not sys.stdin.isatty():
            typer.echo(line)  # the transcript shows what was read
        return line


def check_answers(answers: str) -> None:
    """Every ``--answers`` entry is an answer key or word, or a one-line ConfigError naming the first
    that is not (it was only a warning, and the script went on with the next answer)."""
    from causalplan.assist.words import KEYS, parse_key

    for k, entry in enumerate(answers.split(","), start=1):
        if parse_key(entry) is None:
            raise ConfigError(f"--answers: {entry.strip()[:40]!r} (answer {k}) is not an answer; "
                              f"use {', '.join(KEYS)} (or {', '.join(KEYS.values())})")


def _describe(session: AssistSession) -> str:
    obj, row = session.obj, session.row
    problem = f" — {obj.problem}" if session.task is Task.TROUBLESHOOTING else ""
    return (f"session {row.id} · {obj.display_name} · {row.task}{problem} · planner {row.planner} · "
            f"causal model {session.hcm.name} · seed {row.seed}")


def _history(session: AssistSession, explain: bool = False) -> list[str]:
    lines = [f"  {n:>2}. {action} — {answer}" + (f" (reward {reward:+d})" if explain else "")
             for n, action, answer, reward in session.history()]
    return lines or ["  (no steps yet)"]


def _echo(lines: list[str]) -> None:
    from causalplan.assist.words import wrap

    for line in wrap(lines):
        typer.echo(printable(line, lines=True))  # the LLM's answer and reasons are a server's text


def _confirm_done(session: AssistSession, answers: Answers) -> bool | None:
    """Assembly's ``d`` while the causal model expects more connections: ask first (None: no answer left)."""
    from causalplan.assist.words import plain_label

    left = session.expected_left()
    if not left:
        return True
    shown = ", ".join(plain_label(k, session.task) for k in left[:4]) + (", …" if len(left) > 4 else "")
    _echo([f"   The causal model still expects {plural(len(left), 'more connection', 'more connections')} ({shown})."])
    while True:
        line = answers.ask("   Is the object complete all the same? [y]es / [n]o > ")
        if line is None:
            return None
        word = line.strip().lower()
        if word in ("y", "yes", "n", "no"):
            return word.startswith("y")
        typer.echo("   type y or n")


def play(session: AssistSession, answers: Answers, store_hint: str, *, explain: bool = False,
         working: Working | None = None) -> int:
    """The terminal loop: suggest, ask, store; returns the exit status (0, or 130 after Ctrl-C).

    ``working``: the live line shown while the planner works (one that is already running, e.g.
    since the session was being loaded, is taken over); ``explain``: the paper's terms."""
    from causalplan.assist.record import offered_again
    from causalplan.assist.store import AssistError, SessionChanged
    from causalplan.assist.words import keys_hint, parse_key, plain_action, question, wrap

    working = working or Working()
    working.stop()
    # the embedded backend loads its model on the first call (a remote server has it loaded)
    uses_llm = getattr(getattr(session.planner, "backend", None), "name", "") == "embedded"
    first_llm_call = True
    _echo([_describe(session)])
    if session.steps:
        typer.echo("history:")
        _echo(_history(session, explain))
    try:
        while True:
            try:
                if session.needs_planning:
                    loads = " — loading the model first" if first_llm_call and uses_llm else ""
                    with working.doing(f"planning step {session.step_number} ({session.row.planner}{loads})"):
                        decision = session.suggest()
                    first_llm_call = False
                else:
                    decision = session.suggest()
            except SessionChanged:  # another process (a browser tab) wrote first: suggest() reloaded it
                typer.echo(f"   session {session.id} was changed elsewhere; it is shown as it is now")
                continue
            if decision is None:
                _echo([session.summary(explain=explain)])
                prompt = "the session is over: [u]ndo the last answer / [w]hy (the steps) / [q]uit > "
            else:
                typer.echo("")
                _echo([f"Step {session.step_number} · Try this: {plain_action(decision.action)}"])
                _echo([f"   {why}" for why in session.reason(explain=explain)])
                prompt = "\n".join(wrap([question(session.task)], indent="")) + " > "
            while True:
                line = answers.ask(prompt)
                if line is None:
                    typer.echo(stored_line(session, store_hint))
                    return 0
                key = parse_key(line)
                allowed = ("u", "w", "m", "q") if decision is None else ("y", "n", "s", "u", "w", "m", "q") + (
                    ("d",) if session.task is Task.ASSEMBLY else ())
                if key not in allowed:
                    shown = line.strip()[:40]
                    order = [k for k in ("y", "d", "n", "s", "u", "w", "q") if k in allowed]
                    _echo([f"   {shown!r} is not an answer here; type {keys_hint(order)}" if shown
                           else f"   (an empty line) type {keys_hint(order)}"])
                    continue
                if key == "q":
                    typer.echo(stored_line(session, store_hint))
                    return 0
                if key in ("w", "m"):
                    if decision is None:
                        lines = ["history:", *_history(session, key == "m")]
                    else:
                        lines = session.why() if key == "w" else session.explain()
                    _echo([f"   {x}" for x in lines])
                    if key == "w" and decision is not None:
                        typer.echo("   (type m for more: the planner's own terms and numbers)")
                    continue
                if key == "d" and session.task is Task.ASSEMBLY:
                    sure = _confirm_done(session, answers)
                    if sure is None:
                        typer.echo(stored_line(session, store_hint))
                        return 0
                    if not sure:
                        typer.echo("   not done: answer the step with y (it connected) or n")
                        continue
                again = decision is not None and offered_again(decision.info)
                try:
                    session.answer(key)
                except AssistError as exc:  # nothing to undo; changed by another process (reloaded)
                    typer.echo(f"   {printable(exc)}")
                else:
                    if key == "u":
                        typer.echo("   undone: the last answer was taken back")
                    elif key == "s":
                        _echo([f"   {skip_words(again)}"])
                break
    except KeyboardInterrupt:
        working.stop()
        typer.echo(f"\ninterrupted: {stored_line(session, store_hint)}")
        return 130
    finally:
        working.stop()


def stored_line(session: AssistSession, store_hint: str) -> str:
    """What the terminal says when it leaves a session: how to continue it, or — finished — how to look at it again."""
    command = f"causalplan assist --resume {session.id}{store_hint}"
    if session.status == "ongoing":
        return f"session {session.id} is stored ({session.status}); continue with: {command}"
    return f"session {session.id} is finished ({session.status}) and stored; to look at it again: {command}"


def skip_words(again: bool) -> str:
    """What a skip did: the first one sets the step aside for now; a second one (the step offered again) for good."""
    if again:
        return ("skipped again: it is set aside — not offered again, not ruled out either (it stays in the list of "
                "causes, marked); [u]ndo takes the skip back")
    return "skipped for now: it is offered again when nothing more likely is left"


@app.command("assist")
def assist_command(
    obj_name: str | None = typer.Option(None, "--object", help="Catalogue name or object file (your own object, in YAML)."),
    task: Task | None = typer.Option(None, "--task", help="assembly or troubleshooting."),
    planner_name: str | None = typer.Option(
        None, "--planner", help=f"Any planner that needs no ground truth (default {DEFAULT_PLANNER}; not oracle)."
    ),
    llm: str | None = typer.Option(None, "--llm", help="LLM backend: smollm2, PATH.gguf, openai:MODEL, scripted:FILE."),
    causal_model: str | None = typer.Option(
        None, "--causal-model", help=f"expert, none, crowd#K, aggregate, FILE:LINE… (default {EXPERT})."
    ),
    seed: int | None = typer.Option(
        None, "--seed", min=0, max=MAX_INT, help="The session's seed (default: a random one, stored)."
    ),
    data_dir: str | None = typer.Option(None, "--data-dir", metavar="DIR", help=DATA_DIR_HELP),
    option: list[str] = typer.Option([], "--option", "-o", help="Further planner option key=value; repeatable."),
    store: str | None = typer.Option(None, "--store", help="Results store (default $XDG_DATA_HOME/causalplan/assist.sqlite)."),
    resume: int | None = typer.Option(None, "--resume", metavar="ID", min=1, max=MAX_INT, help="Continue stored session ID."),
    list_sessions: bool = typer.Option(False, "--list", help="List the stored sessions."),
    answers: str | None = typer.Option(None, "--answers", help="Answers for scripts, e.g. y,n,s,u (else stdin)."),
    explain: bool = typer.Option(
        False, "--explain", help="Show each step in the paper's terms (the hybrid's case, the belief, the reward)."
    ),
) -> None:
    """Help a person troubleshoot or assemble a real object: suggest a step, ask whether it worked, store it."""
    # from the first moment: the imports and the planner's model take a while. The entry point drew the
    # line before it imported this module (causalplan.cli.entry); it is taken over and goes on ticking.
    early = take_early()
    working = early or Working()
    if list_sessions:
        working.stop()
    elif early is None:  # the entry point's line already says this, in the words it was typed (--resume 03)
        working.show("starting the session" if resume is None else f"loading session {resume}")
    try:
        _assist(obj_name, task, planner_name, llm, causal_model, seed, option, store, resume, list_sessions, answers,
                explain, working, data_dir)
    finally:
        working.stop()


def _assist(obj_name: str | None, task: Task | None, planner_name: str | None, llm: str | None,
            causal_model: str | None, seed: int | None, option: list[str], store: str | None, resume: int | None,
            list_sessions: bool, answers: str | None, explain: bool, working: Working, data_dir: str | None = None) -> None:
    from causalplan.assist.session import AssistSession
    from causalplan.assist.start import create_session, refuse_oracle
    from causalplan.cli.option_args import parse_options

    starts = {"--object": obj_name, "--task": task, "--planner": planner_name, "--llm": llm,
              "--causal-model": causal_model, "--seed": seed, "--option": option or None, "--data-dir": data_dir}
    given = [flag for flag, value in starts.items() if value is not None]
    if answers is not None:
        check_answers(answers)
    if list_sessions and (given or resume is not None or answers is not None):
        raise ConfigError("--list lists the stored sessions: give it alone (with --store)")
    if resume is not None and given:
        raise ConfigError(f"--resume continues a stored session as it was started: give it without {', '.join(given)}")
    if store is not None and not store.strip():
        raise ConfigError("--store '': give the results store's file (or leave --store out for the default)")
    if (list_sessions or resume is not None) and store is not None and _missing_file(store):
        raise ConfigError(f"--store {store}: no such file (a new session creates it)")
    st = _store(store)
    hint = f" --store {store}" if store else ""
    if list_sessions:
        _print_list(st)
        return
    if resume is not None:
        session = AssistSession(st, resume)
    else:
        if obj_name is None or task is None:
            raise ConfigError("give --object and --task to start a session, --resume ID to continue one, or --list")
        planner = planner_name or DEFAULT_PLANNER
        refuse_oracle(planner)
        options = parse_options(option)
        if llm is not None:
            options["llm"] = llm
        working.show(f"starting the session (loading the {planner} planner)")
        session = create_session(st, obj_name, task, planner, options, causal_model or EXPERT, seed, data_dir=data_dir)
        working.stop()
        typer.echo(f"new session {session.id} in {st.url.removeprefix('sqlite:///')}")
    status = play(session, Answers(answers), hint, explain=explain, working=working)
    if status:
        raise typer.Exit(status)


def _print_list(st: AssistStore) -> None:
    rows = st.sessions()
    if not rows:
        typer.echo(f"no sessions in {st.url}")
        return
    typer.echo(f"{'id':>4}  {'status':<9} {'object':<16} {'task':<16} {'planner':<10} {'steps':>5} {'reward':>6}  updated")
    for r in rows:
        typer.echo(f"{r.id:>4}  {r.status:<9} {r.object[:16]:<16} {r.task:<16} {r.planner[:10]:<10} {r.steps:>5} "
                   f"{r.reward:>6}  {r.updated_at[:19].replace('T', ' ')}")


@app.command("serve")
def serve_command(
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind (default: this machine only)."),
    port: int = typer.Option(8000, "--port", min=0, max=65535, help="Port (0: any free port)."),
    store: str | None = typer.Option(None, "--store", help="Results store (default $XDG_DATA_HOME/causalplan/assist.sqlite)."),
    files: list[str] = typer.Option(
        [], "--files", metavar="DIR",
        help="A folder whose files the form may name (scripted:FILE, a GGUF, a causal-model file); repeatable. "
             "Default: none (objects are uploaded).",
    ),
    data_dir: str | None = typer.Option(None, "--data-dir", metavar="DIR", help=DATA_DIR_HELP),
    allow_host: list[str] = typer.Option(
        [], "--allow-host", metavar="NAME",
        help="A host name browsers may use for this server (besides the loopback names and --host); repeatable. "
             "With --host 0.0.0.0 and none given, any name (a DNS-rebinding page too).",
    ),
    jobs: int = typer.Option(_LIMITS.jobs, "--jobs", min=1, max=256, metavar="N",
                             help="Planner work at once (starting a session, planning a step): its threads."),
    queue: int = typer.Option(_LIMITS.queue, "--queue", min=0, max=100_000, metavar="N",
                              help="Planner work waiting beyond --jobs; more is refused (503, Retry-After)."),
    starts_per_client: int = typer.Option(
        _LIMITS.starts_per_client, "--starts-per-client", min=1, max=100_000, metavar="N",
        help="Starts of one client address going at once; one more is refused (429, Retry-After)."),
    keep_sessions: int = typer.Option(_LIMITS.keep_sessions, "--keep-sessions", min=1, max=100_000, metavar="N",
                                      help="Sessions kept in memory (the least recently used leave it first)."),
    idle_s: float = typer.Option(_LIMITS.idle_s, "--idle-s", min=0, max=86_400, metavar="SECONDS",
                                 help="Seconds after which an unused session leaves memory (it is in the store)."),
) -> None:
    """A local web app for the assistant's sessions (the same store as `causalplan assist`)."""
    try:
        import uvicorn

        from causalplan.assist.serving import ServeLimits, server_config
        from causalplan.assist.web import create_app, served_hosts
    except ImportError as exc:
        raise ConfigError(f"causalplan serve needs the 'serve' extra: pip install 'causalplan[serve]' ({exc})") from None
    from pathlib import Path

    folders = [Path(f).expanduser() for f in files]
    for folder in folders:
        if not folder.is_dir():
            raise ConfigError(f"--files {folder}: not a folder")
    if store is not None and not store.strip():
        raise ConfigError("--store '': give the results store's file (or leave --store out for the default)")
    st = _store(store)
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host == "localhost"
    sock = _listen(host, port)
    bound = sock.getsockname()[1]
    if not loopback:
        print(f"warning: serving on {host}: anyone who can reach it can read and answer the sessions", file=sys.stderr)
    shown = f"[{host}]" if ":" in host else host
    print(f"causalplan serve: sessions in {st.url}; open http://{shown}:{bound}/", file=sys.stderr)
    limits = ServeLimits(jobs=jobs, queue=queue, starts_per_client=starts_per_client, keep_sessions=keep_sessions,
                         idle_s=idle_s)
    app = create_app(st, hosts=served_hosts(host, allow_host), files=folders, data_dir=data_dir, limits=limits)
    uvicorn.Server(server_config(app, limits)).run(sockets=[sock])


def _listen(host: str, port: int) -> socket.socket:
    """A listening socket on ``host``:``port``, or a one-line ConfigError (port in use, unknown host)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(address)
            sock.listen(128)
        except OSError:
            sock.close()
            raise
    except OSError as exc:
        raise ConfigError(f"--host {host} --port {port}: cannot listen there ({exc.strerror or exc})") from None
    return sock


__all__ = ["Answers", "assist_command", "play", "serve_command"]
