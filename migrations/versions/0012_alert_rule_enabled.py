"""alert rules can be disabled

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-25

``alert_rules.enabled``: a disabled rule is kept (its scope, condition and events) but decides
nothing until it is enabled again. Every rule stored before is enabled.
"""
import sqlalchemy as sa
from alembic import op

revision = '0012'
down_revision = '0011'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column('alert_rules', sa.Column('enabled', sa.Boolean(), server_default=sa.true(), nullable=False))


def downgrade() -> None:
    with op.batch_alter_table('alert_rules', schema=None, recreate='never') as batch:  # in place
        batch.drop_column('enabled')
