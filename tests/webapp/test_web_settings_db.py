"""Settings (file < environment < flags) and the database (migrations match the models, WAL)."""

from __future__ import annotations

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.script import ScriptDirectory
from alembic.runtime.migration import MigrationContext
from sqlalchemy import text

from rehap_webapp.db.engine import Database, alembic_config
from rehap_webapp.db.models import Base
from rehap_webapp.settings import load_settings


def test_settings_come_from_file_then_environment_then_flags(tmp_path, monkeypatch) -> None:
    config = tmp_path / "web.toml"
    config.write_text('port = 9001\nsession_hours = 2.5\nzenoh_connect = ["tcp/127.0.0.1:7500"]\n')
    from_file = load_settings(str(config))
    assert (from_file.port, from_file.session_hours, from_file.zenoh_connect) == (9001, 2.5, ["tcp/127.0.0.1:7500"])
    assert from_file.host == "127.0.0.1"  # loopback unless told otherwise
    monkeypatch.setenv("REHAP_WEB_PORT", "9002")
    assert load_settings(str(config)).port == 9002
    assert load_settings(str(config), port=9003).port == 9003
    assert load_settings(None, data_dir=str(tmp_path)).database_url == f"sqlite:///{tmp_path / 'webapp.sqlite3'}"
    with pytest.raises(ValueError, match="does not exist"):
        load_settings(str(tmp_path / "missing.toml"))
    config.write_text("prot = 1\n")
    with pytest.raises(ValueError, match="prot"):
        load_settings(str(config))


def test_the_migrations_build_exactly_the_models_schema_in_wal_mode(tmp_path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'w.sqlite3'}")
    db.migrate()
    db.migrate()  # idempotent
    with db.engine.connect() as connection:
        assert compare_metadata(MigrationContext.configure(connection), Base.metadata) == []
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        head = ScriptDirectory.from_config(alembic_config()).get_current_head()  # one head, whoever added the last
        assert connection.execute(text("SELECT version_num FROM alembic_version")).scalar() == head
    db.close()


def test_migration_0004_stores_the_summary_of_the_versions_saved_before(tmp_path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'w.sqlite3'}")
    config = alembic_config()
    with db.engine.begin() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, "0003")
        connection.execute(text("INSERT INTO routines (id, name, description, created_s, latest_version) "
                                "VALUES (1, 'r', '', 0, 2)"))
        connection.execute(text("INSERT INTO routine_versions (routine_id, version, text, created_s, created_by) "
                                "VALUES (1, 1, 't1a1b1\nd1\n', 0, 'x'), (1, 2, 'not a routine', 0, 'x')"))
    db.migrate()
    with db.engine.connect() as connection:
        rows = connection.execute(text("SELECT version, segments, duration_s FROM routine_versions ORDER BY version")).all()
    assert [tuple(r) for r in rows] == [(1, 2, 2.0), (2, 0, 0.0)]
    db.close()
