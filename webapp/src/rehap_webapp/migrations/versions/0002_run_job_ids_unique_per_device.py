"""run job ids unique per device

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17 12:40:41.523426
"""
from alembic import op
import sqlalchemy as sa


revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


# SQLite keeps 0001's unique constraint on runs.job_id unnamed; batch mode
# names the reflected one by this convention so that it can be dropped.
NAMING = {"uq": "uq_%(table_name)s_%(column_0_name)s"}


def upgrade() -> None:
    # a gateway's job ids are its own ("job-1", ...): unique per device, not across devices
    with op.batch_alter_table("runs", naming_convention=NAMING) as batch_op:
        batch_op.drop_constraint("uq_runs_job_id", type_="unique")
        batch_op.create_unique_constraint("uq_runs_device_id", ["device_id", "job_id"])


def downgrade() -> None:
    with op.batch_alter_table("runs", naming_convention=NAMING) as batch_op:
        batch_op.drop_constraint("uq_runs_device_id", type_="unique")
        batch_op.create_unique_constraint("uq_runs_job_id", ["job_id"])
