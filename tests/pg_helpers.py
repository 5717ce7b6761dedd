"""A throw-away PostgreSQL cluster for the tests: initdb in a temporary folder, a unix socket only.

The server listens on no TCP address at all (``listen_addresses=''``): clients reach it through the
socket in its own private folder (``unix_socket_directories``). Passwords are checked
(``scram-sha-256``), so every store URL the tests use carries a password, as a real one would.
initdb and the server refuse to run as root: as root (CI), they run as the ``postgres`` user
Debian's package creates, through ``runuser``.

:func:`find_server` says why no server can be started (no binaries, no user to run them), or
returns a :class:`PgServer` that :meth:`PgServer.start` brings up. Tests get a fresh database each
(:meth:`PgServer.create_database`), and the fault tests stop and restart the server.

The two-host test runs a server inside a network namespace of its own (``prefix``: the command that enters
it) that also listens on that namespace's private address (``listen``, on PostgreSQL's port 5432; :meth:`PgServer.allow_network`
lets its clients in with a password); the unix socket is there in every case.
"""

from __future__ import annotations

import glob
import os
import pwd
import secrets
import shutil
import subprocess
import tempfile
from pathlib import Path
from urllib.parse import quote

#: Bounds for pg_ctl (seconds): they tell a hang from a slow machine, never a speed.
PG_CTL_TIMEOUT_S = 100


def _bindir() -> Path | None:
    """The folder of initdb, pg_ctl and postgres: Debian's newest /usr/lib/postgresql/N/bin, else the PATH's."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[-3]) if
                   Path(p).parts[-3].isdigit() else 0)
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).resolve().parent if initdb else None


class PgServer:
    """One PostgreSQL cluster in a temporary folder (``root``), reached through its unix socket."""

    user = "postgres"

    def __init__(self, bindir: Path, run_as: str | None):
        self.bindir = bindir
        self.run_as = run_as  # the system user the server runs as (None: this one)
        self.prefix: tuple[str, ...] = ()  # a command that runs pg_ctl elsewhere (a network namespace)
        self.listen = ""  # TCP addresses (listen_addresses): none
        self.password = "pw-" + secrets.token_hex(8)
        self.root = Path(tempfile.mkdtemp(prefix="cp-pg-", dir="/tmp"))  # short: a socket path has ~100 bytes
        self.data = self.root / "data"
        self.socket_dir = self.root
        self.log = self.root / "server.log"
        self._databases = 0
        if run_as is not None:
            entry = pwd.getpwnam(run_as)
            os.chown(self.root, entry.pw_uid, entry.pw_gid)

    # ----- the server process ----------------------------------------------------------
    def _run(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        cmd = [str(self.bindir / args[0]), *args[1:]]
        if self.run_as is not None:
            cmd = ["runuser", "-u", self.run_as, "--", *cmd]
        cmd = [*self.prefix, *cmd]
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=PG_CTL_TIMEOUT_S + 20, cwd=self.root)
        if check and result.returncode != 0:
            raise RuntimeError(f"{' '.join(args[:2])} failed ({result.returncode}): {result.stderr[-2000:]}"
                               f"{self.server_log()}")
        return result

    def server_log(self) -> str:
        try:
            return "\nserver log:\n" + self.log.read_text(errors="replace")[-2000:]
        except OSError:
            return ""

    def init(self) -> None:
        pwfile = self.root / "pw"
        pwfile.write_text(self.password + "\n", encoding="utf-8")
        if self.run_as is not None:
            entry = pwd.getpwnam(self.run_as)
            os.chown(pwfile, entry.pw_uid, entry.pw_gid)
        self._run("initdb", "-D", str(self.data), "-U", self.user, f"--pwfile={pwfile}", "--auth=scram-sha-256",
                  "-E", "UTF8", "--locale=C", "--no-sync", "--no-instructions")
        pwfile.unlink()

    def start(self) -> None:
        options = (
            f"-c listen_addresses='{self.listen}' "  # by default no TCP socket at all: the unix socket below only
            f"-c unix_socket_directories={self.socket_dir} -c unix_socket_permissions=0777 "
            "-c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=200 "
            "-c shared_buffers=16MB"
        )
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-w", "-t", str(PG_CTL_TIMEOUT_S), "-o", options,
                  "start")

    def allow_network(self, cidr: str) -> None:
        """Let clients from ``cidr`` in over TCP, with the password (before :meth:`start`)."""
        with (self.data / "pg_hba.conf").open("a", encoding="utf-8") as hba:
            hba.write(f"host all all {cidr} scram-sha-256\n")

    def stop(self, mode: str = "fast") -> None:
        """Stop the server (``fast``: clients see AdminShutdown; ``immediate``: no checkpoint)."""
        self._run("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "-t", str(PG_CTL_TIMEOUT_S), "stop")

    def running(self) -> bool:
        return self._run("pg_ctl", "-D", str(self.data), "status", check=False).returncode == 0

    def ensure_running(self) -> None:
        if not self.running():
            self.start()

    def remove(self) -> None:
        if self.running():
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "-t", str(PG_CTL_TIMEOUT_S), "stop",
                      check=False)
        shutil.rmtree(self.root, ignore_errors=True)

    # ----- databases -------------------------------------------------------------------
    def url(self, database: str = "postgres", *, driver: str = "postgresql+psycopg") -> str:
        """A SQLAlchemy URL of ``database`` on this server (with the password, as a user would write it)."""
        return f"{driver}://{self.user}:{quote(self.password)}@/{database}?host={self.socket_dir}"

    def connect(self, database: str = "postgres"):  # type: ignore[no-untyped-def]
        import psycopg

        return psycopg.connect(host=str(self.socket_dir), user=self.user, password=self.password, dbname=database,
                               autocommit=True, connect_timeout=30)

    def create_database(self) -> str:
        """A new empty database; its SQLAlchemy URL."""
        self._databases += 1
        name = f"t{os.getpid()}_{self._databases}"
        with self.connect() as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def listen_addresses(self) -> str:
        with self.connect() as conn:
            row = conn.execute("SHOW listen_addresses").fetchone()
        return str(row[0]) if row else ""


def find_server() -> PgServer | str:
    """A server ready to :meth:`~PgServer.init`, or why none can be started here."""
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return "psycopg is not installed (pip install 'causalplan[postgres]')"
    bindir = _bindir()
    if bindir is None or not (bindir / "pg_ctl").exists() or not (bindir / "postgres").exists():
        return "no PostgreSQL server binaries (initdb, pg_ctl, postgres): apt-get install postgresql"
    run_as = None
    if os.geteuid() == 0:  # initdb and postgres refuse root
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            return "running as root and there is no 'postgres' user to run the server as"
        if shutil.which("runuser") is None:
            return "running as root and there is no runuser to start the server as 'postgres'"
        run_as = "postgres"
    return PgServer(bindir, run_as)
