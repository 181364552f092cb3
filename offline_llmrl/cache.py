"""A SQLite decision cache keyed by backend, model and the exact prompt bytes.

WAL journal with synchronous=NORMAL: a committed row survives the writer being killed, and
many runs (processes) share one file.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import threading
from pathlib import Path
from typing import Any

from offline_llmrl.decision import Decision, DecisionRequest
from offline_llmrl.errors import OfflineLLMRLError

_SCHEMA = """
CREATE TABLE IF NOT EXISTS decisions (
    key TEXT PRIMARY KEY,
    backend TEXT NOT NULL,
    model TEXT NOT NULL,
    best TEXT NOT NULL,
    second TEXT,
    raw TEXT,
    latency_s REAL,
    created REAL DEFAULT (julianday('now'))
)
"""


class CacheError(OfflineLLMRLError):
    """A decision cache file that cannot be read."""


def cache_key(backend: str, model: str, request: DecisionRequest) -> str:
    return _key(backend, model, request.prompt_bytes())


def completion_key(backend: str, model: str, messages: list[dict[str, str]], grammar: str | None,
                   max_tokens: int) -> str:
    """A ``complete`` call's row: a leading tag keeps it apart from every decision's key."""
    body = json.dumps(["complete", messages, grammar, max_tokens], ensure_ascii=False).encode()
    return _key(backend, model, body)


def _key(backend: str, model: str, body: bytes) -> str:
    h = hashlib.sha256()
    for part in (backend.encode(), b"\0", model.encode(), b"\0", body):
        h.update(part)
    return h.hexdigest()


class DecisionCache:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self.hits = 0
        self.misses = 0
        try:
            with self._conn() as c:
                c.execute(_SCHEMA)
        except sqlite3.DatabaseError as e:
            raise CacheError(f"{self.path} is not a decision cache ({e}); move it aside (a new "
                             "one is made) or pass --no-cache") from None

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=30, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            self._local.conn = conn
        return conn

    def get(self, key: str) -> Decision | None:
        row = self._conn().execute(
            "SELECT best, second, raw, latency_s FROM decisions WHERE key = ?", (key,)
        ).fetchone()
        if row is None:
            self.misses += 1
            return None
        self.hits += 1
        return Decision(best=row[0], second=row[1], raw=row[2] or "", latency_s=0.0,
                        cached=True, extra={"model_latency_s": row[3]})

    def put(self, key: str, backend: str, model: str, d: Decision) -> None:
        self._conn().execute(
            "INSERT OR REPLACE INTO decisions (key, backend, model, best, second, raw, latency_s)"
            " VALUES (?, ?, ?, ?, ?, ?, ?)",
            (key, backend, model, d.best, d.second, d.raw, d.latency_s),
        )

    def __len__(self) -> int:
        return self._conn().execute("SELECT COUNT(*) FROM decisions").fetchone()[0]

    @property
    def hit_rate(self) -> float:
        n = self.hits + self.misses
        return self.hits / n if n else 0.0


class CachedBackend:
    """Wraps a backend: a stored decision comes back without calling the model."""

    def __init__(self, backend, cache: DecisionCache) -> None:
        self.backend = backend
        self.cache = cache
        self.name = backend.name
        self.model_id = backend.model_id
        self.overlaps = getattr(backend, "overlaps", False)
        self.parallel = getattr(backend, "parallel", False)

    def lookup(self, request: DecisionRequest) -> Decision | None:
        """The stored decision, without asking the model."""
        return self.cache.get(cache_key(self.name, self.model_id, request))

    def decide(self, request: DecisionRequest) -> Decision:
        key = cache_key(self.name, self.model_id, request)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        d = self.backend.decide(request)
        if d.valid:
            self.cache.put(key, self.name, self.model_id, d)
        return d

    def complete(self, messages: list[dict[str, str]], grammar: str | None, max_tokens: int) -> str:
        """A stored text comes back as it was; greedy decoding makes it the same answer."""
        key = completion_key(self.name, self.model_id, messages, grammar, max_tokens)
        hit = self.cache.get(key)
        if hit is not None:
            return hit.raw
        text = self.backend.complete(messages, grammar, max_tokens)
        self.cache.put(key, self.name, self.model_id, Decision(best="", raw=text))
        return text


def unwrap(backend: Any) -> Any:
    """The backend itself, under a ``CachedBackend`` if it is wrapped in one."""
    return backend.backend if isinstance(backend, CachedBackend) else backend
