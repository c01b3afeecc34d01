"""The database: an engine from a URL, SQLite tuned for one writer and many
readers (WAL), and the schema brought to the newest migration at start.

SQLite is what the tests exercise. Another database that SQLAlchemy 2 and
Alembic support can be named by URL (``--db postgresql+psycopg://…``, with
its driver installed), but only SQLite is tested here.
"""

from __future__ import annotations

from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Iterator

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

__all__ = ["Database", "alembic_config"]


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=FULL")  # a committed run record survives a power cut
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute("PRAGMA busy_timeout=10000")
    cursor.close()


def alembic_config() -> Config:
    config = Config()
    config.set_main_option("script_location", str(resources.files("rehap_webapp") / "migrations"))
    return config


# Sync endpoints run on AnyIO's worker threads (40 by default), each holding
# a connection while it works: a pool smaller than that queues requests
# behind each other (and, before the recorder had its own, behind it).
POOL_SIZE = 20
POOL_OVERFLOW = 30


class Database:
    """An engine, a session factory, and :meth:`migrate`."""

    def __init__(self, url: str, *, pool_size: int = POOL_SIZE, max_overflow: int = POOL_OVERFLOW) -> None:
        self.url = url
        self._pool_size, self._max_overflow = pool_size, max_overflow
        parsed = make_url(url)
        self.is_sqlite = parsed.get_backend_name() == "sqlite"
        self.in_memory = self.is_sqlite and parsed.database in (None, "", ":memory:")
        # (an in-memory SQLite has one connection per thread: no pool to size)
        kwargs: dict = {} if self.in_memory else {"pool_size": pool_size, "max_overflow": max_overflow}
        if self.is_sqlite:
            if not self.in_memory:
                Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
            kwargs["connect_args"] = {"check_same_thread": False, "timeout": 10}
        self.engine: Engine = create_engine(url, **kwargs)
        if self.is_sqlite:
            event.listen(self.engine, "connect", _sqlite_pragmas)
        self.sessions = sessionmaker(self.engine, expire_on_commit=False)

    def migrate(self) -> None:
        """Upgrade the schema to the newest migration (idempotent)."""
        config = alembic_config()
        with self.engine.begin() as connection:
            config.attributes["connection"] = connection
            command.upgrade(config, "head")

    @contextmanager
    def transaction(self) -> Iterator[Session]:
        """A session whose work is committed together or not at all."""
        with self.sessions() as session, session.begin():
            yield session

    @property
    def connections(self) -> int | None:
        """The most connections the pool hands out at once (None: an in-memory database, no pool)."""
        return None if self.in_memory else self._pool_size + self._max_overflow

    def dedicated(self) -> "Database":
        """The same database through a connection of its own, for a writer
        that must never wait for the request pool (the run recorder). An
        in-memory database cannot be opened twice: itself then."""
        return self if self.in_memory else Database(self.url, pool_size=1, max_overflow=0)

    def close(self) -> None:
        self.engine.dispose()
