"""routine_versions.segments, duration_s: stored at save time

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18 12:00:00
"""
from alembic import op
import sqlalchemy as sa


revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # a version's segment count and duration (against the device envelope), kept so that reading a
    # routine never compiles it again; the versions saved before are compiled once, here
    op.add_column("routine_versions", sa.Column("segments", sa.Integer(), nullable=True))
    op.add_column("routine_versions", sa.Column("duration_s", sa.Float(), nullable=True))
    from rehap_routines import ENVELOPE, RoutineError, check

    connection = op.get_bind()
    table = sa.table("routine_versions", sa.column("id", sa.Integer), sa.column("text", sa.Text),
                     sa.column("segments", sa.Integer), sa.column("duration_s", sa.Float))
    for row in connection.execute(sa.select(table.c.id, table.c.text)).all():
        try:
            compiled = check(row.text, "routine", ENVELOPE)
            segments, duration_s = len(compiled.segments), compiled.duration_s
        except RoutineError:
            segments, duration_s = 0, 0.0
        connection.execute(table.update().where(table.c.id == row.id).values(segments=segments, duration_s=duration_s))


def downgrade() -> None:
    with op.batch_alter_table("routine_versions") as batch_op:
        batch_op.drop_column("duration_s")
        batch_op.drop_column("segments")
