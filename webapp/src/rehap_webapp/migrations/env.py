"""Alembic environment: runs on the connection Database.migrate() hands it."""

from alembic import context

from rehap_webapp.db.models import Base

connection = context.config.attributes.get("connection")
if connection is None:  # pragma: no cover - the app always passes one
    raise RuntimeError("run migrations through rehap_webapp.db.engine.Database.migrate()")
context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
with context.begin_transaction():
    context.run_migrations()
