"""users.language: the console's language per user

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18 09:00:00
"""
from alembic import op
import sqlalchemy as sa


revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # the therapist console's language (en | es); existing users get English
    op.add_column("users", sa.Column("language", sa.String(length=8), nullable=False, server_default="en"))


def downgrade() -> None:
    with op.batch_alter_table("users") as batch_op:
        batch_op.drop_column("language")
