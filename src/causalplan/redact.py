"""Secrets never leave the process: one place that removes them from text, URLs and JSON.

Everything causalplan prints, logs or stores that may carry a secret goes through
:func:`redact` (text), :func:`redact_url` (a URL), :func:`redact_password` (a results store's URL) or
:func:`redact_json` (a JSON value):
error messages (a server's 401 body may echo the key), planner settings (``base_url``),
experiment configs in the results store, reports built from it, and log records of the
``causalplan``, ``openai`` and ``httpx`` loggers (:func:`install_log_filter`).

What is removed:

- ``Authorization``-like values: ``Bearer …``, ``Basic …``, ``Token …``, and the value of
  ``Authorization:`` / ``api-key:`` / ``x-api-key:`` header lines;
- OpenAI-style keys ``sk-…`` (also ``sk-proj-…``) wherever they appear;
- secrets in query strings or ``key=value`` text: ``api_key``, ``api-key``, ``apikey``, ``key``,
  ``token``, ``access_token``, ``secret``, ``password``, ``sig``/``signature``…;
- URL credentials ``scheme://user:pass@host`` → ``scheme://***@host``;
- any value registered with :func:`register_secret` (the API key a backend was given), in
  whatever text it shows up.
"""

from __future__ import annotations

import logging
import re
import threading
from typing import Any
from urllib.parse import SplitResult, parse_qsl, urlencode, urlsplit, urlunsplit

from causalplan.untrusted import printable

MASK = "***"

_SECRET_NAMES = (
    r"api[_-]?key|apikey|key|token|access[_-]?token|refresh[_-]?token|auth|secret|client[_-]?secret|password|passwd|pwd"
    r"|sig|signature"
)
_QUERY_SECRET = re.compile(rf"(?i)^(?:{_SECRET_NAMES})$")
#: In free text ``key`` and ``sig`` are ordinary words; they count as secret names only in a query string.
_TEXT_SECRET_NAMES = "|".join(n for n in _SECRET_NAMES.split("|") if n not in ("key", "sig"))

_PATTERNS: list[tuple[re.Pattern[str], str]] = [
    # user:pass@ (or a lone token@) in any URL; a results store's ``user:***@`` (already masked, its user name
    # kept: redact_password) is left as it is, so a store is shown one way in every line
    (re.compile(r"(?i)\b([a-z][a-z0-9+.\-]*://)(?![^/\s@'\"<>:]*:\*\*\*@)[^/\s@'\"<>]+@"), rf"\1{MASK}@"),
    # Authorization: <scheme> <value>, api-key: <value> (header lines and JSON-ish "authorization": "...")
    (
        re.compile(r"(?i)((?:proxy-)?authorization|x-api-key|api-key|openai-api-key)(['\"]?\s*[:=]\s*['\"]?)((?:bearer|basic|token)\s+)?[^\s'\",;}]+"),
        rf"\1\2\3{MASK}",
    ),
    (re.compile(r"(?i)\b(bearer)\s+[A-Za-z0-9._~+/=\-]{6,}"), rf"\1 {MASK}"),
    (re.compile(r"\b(Basic)\s+(?=[A-Za-z0-9+/=]*(?:[a-z][A-Z]|[0-9=+/]))[A-Za-z0-9+/]{8,}={0,2}"), rf"\1 {MASK}"),
    # OpenAI-style keys anywhere
    (re.compile(r"\bsk-[A-Za-z0-9_\-]{6,}"), f"sk-{MASK}"),
    # key=value secrets in query strings and text (api_key=..., ?token=...); the bare words
    # ``key`` and ``sig`` only in a query string (``-o key=value`` in a message is no secret)
    (re.compile(rf"(?i)(?<![A-Za-z0-9_])((?:{_TEXT_SECRET_NAMES})\s*=\s*)[^\s&'\"<>,;)]+"), rf"\1{MASK}"),
    (re.compile(r"(?i)([?&](?:key|sig)=)[^\s&'\"<>,;)#]+"), rf"\1{MASK}"),
    # JSON-ish "api_key": "..."
    (re.compile(rf"(?i)(['\"](?:{_SECRET_NAMES})['\"]\s*:\s*['\"])[^'\"]+"), rf"\1{MASK}"),
]

_KNOWN: set[str] = set()
_KNOWN_LOCK = threading.Lock()


def register_secret(value: str | None) -> None:
    """Redact this exact value wherever it appears from now on (e.g. the API key in use).

    Values shorter than 8 characters (placeholders like ``not-needed`` are fine) are ignored
    to avoid masking ordinary words.
    """
    if value and len(value) >= 8 and value not in ("not-needed",):
        with _KNOWN_LOCK:
            _KNOWN.add(value)


def redact_known(text: str) -> str:
    """``text`` with only the registered secrets (:func:`register_secret`: API keys) replaced by
    ``***`` — for text that is data, such as an LLM's answer, which the patterns of :func:`redact`
    would alter ("Remove the bearer bracket")."""
    with _KNOWN_LOCK:
        known = sorted(_KNOWN, key=len, reverse=True)
    for value in known:
        if value in text:
            text = text.replace(value, MASK)
    return text


def redact(text: object) -> str:
    """``text`` with every secret replaced by ``***`` (see the module docstring)."""
    s = redact_known(str(text))
    for pattern, repl in _PATTERNS:
        s = pattern.sub(repl, s)
    return s


def _url_parts(url: str | None) -> SplitResult | str | None:
    """The parts of a URL with a scheme and a host, or what to show instead: None for None, the text
    redacted as any text for anything else (not a URL, or one that does not split)."""
    if url is None:
        return None
    try:
        parts = urlsplit(str(url).strip())
    except ValueError:
        return redact(url)
    if not parts.scheme or not parts.netloc:
        return redact(url)
    return parts


def redact_url(url: str | None) -> str | None:
    """A URL without credentials (``user:pass@``) and with secret query values masked."""
    parts = _url_parts(url)
    if not isinstance(parts, SplitResult):
        return parts
    userinfo, _, netloc = parts.netloc.rpartition("@")
    if userinfo:  # masked whole (a user name may be a key), unless it is a store's, already masked (user:***)
        netloc = f"{userinfo if userinfo.endswith(':' + MASK) else MASK}@{netloc}"
    query = parts.query
    if query:
        pairs = parse_qsl(query, keep_blank_values=True)
        query = urlencode([(k, MASK if _QUERY_SECRET.match(k) else v) for k, v in pairs], safe="*")
    return redact(urlunsplit((parts.scheme, netloc, parts.path, query, "")))


def redact_password(url: str | None) -> str | None:
    """A URL with only its password masked (``user:***@host``; a user name alone is kept) and secret
    query values masked: how a results store's URL is shown. The user name is no secret, and a URL
    without a password (the password in ``PGPASSWORD`` or ``~/.pgpass``) stays one that can be pasted."""
    parts = _url_parts(url)
    if not isinstance(parts, SplitResult):
        return parts
    userinfo, at, host = parts.netloc.rpartition("@")
    if at and ":" in userinfo:
        userinfo = f"{userinfo.split(':', 1)[0]}:{MASK}"
    netloc = f"{userinfo}@{host}" if at else host
    query = parts.query
    pairs = parse_qsl(query, keep_blank_values=True) if query else []
    if any(_QUERY_SECRET.match(k) for k, _ in pairs):
        query = urlencode([(k, MASK if _QUERY_SECRET.match(k) else v) for k, v in pairs], safe="*/")
    return redact_known(urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment)))


_DEFAULT_PORTS = {"http": 80, "https": 443}


def normalise_endpoint(url: str | None) -> str:
    """``scheme://host:port/path`` of an endpoint: credentials, query and fragment dropped,
    scheme and host lower-cased, the default port made explicit, no trailing slash.
    What the response cache keys on (two spellings of one server share answers, two servers never do).
    """
    if not url:
        return ""
    try:
        parts = urlsplit(str(url).strip())
        port = parts.port
    except ValueError:
        return redact(url)
    scheme = (parts.scheme or "http").lower()
    host = (parts.hostname or "").lower()
    if ":" in host:  # IPv6
        host = f"[{host}]"
    port = port or _DEFAULT_PORTS.get(scheme)
    path = parts.path.rstrip("/")
    return f"{scheme}://{host}{f':{port}' if port else ''}{path}"


def redact_json(value: Any) -> Any:
    """A JSON value (dicts, lists, strings…) with every string redacted; keys named like a
    secret (``api_key``, ``authorization``, ``password``…) have their value masked."""
    if isinstance(value, str):
        return redact(value)
    if isinstance(value, dict):
        out: dict[Any, Any] = {}
        for k, v in value.items():
            if isinstance(k, str) and _is_secret_key(k) and v not in (None, "", False):
                out[k] = MASK
            else:
                out[k] = redact_json(v)
        return out
    if isinstance(value, list | tuple):
        return [redact_json(v) for v in value]
    return value


def _is_secret_key(key: str) -> bool:
    k = key.strip().lower()
    if k in ("authorization", "proxy-authorization", "x-api-key"):
        return True
    return k not in ("key", "sig") and bool(_QUERY_SECRET.match(k))


class RedactingFilter(logging.Filter):
    """Redacts the message of every record it sees (installed by :func:`install_log_filter`), and shows its
    control characters escaped (:func:`~causalplan.untrusted.printable`: a log line may quote a server)."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            message = record.getMessage()
        except Exception:  # a broken format string: leave it to logging
            return True
        clean = printable(redact(message))
        if clean != message:
            record.msg, record.args = clean, None
        return True


_FILTER = RedactingFilter()
LOGGERS = ("causalplan", "causalplan.llm", "causalplan.experiments", "openai", "openai._base_client", "httpx", "httpx2")


def install_log_filter() -> None:
    """Put :class:`RedactingFilter` on causalplan's loggers and on those of the HTTP stack
    (a logger's filter sees only records logged on that logger, hence the list)."""
    for name in LOGGERS:
        logger = logging.getLogger(name)
        if _FILTER not in logger.filters:
            logger.addFilter(_FILTER)
