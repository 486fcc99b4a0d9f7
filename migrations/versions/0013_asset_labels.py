"""assets carry labels

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-25

``assets.labels``: the asset's labels, a JSON list of strings (``test-record`` marks a
run-to-failure test record, which the dashboard's overview hides by default; docs/ui.md).
Every asset stored before has none.
"""
import sqlalchemy as sa
from alembic import op

revision = '0013'
down_revision = '0012'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column('assets', sa.Column('labels', sa.JSON(), server_default='[]', nullable=False))


def downgrade() -> None:
    with op.batch_alter_table('assets', schema=None, recreate='never') as batch:  # in place
        batch.drop_column('labels')
