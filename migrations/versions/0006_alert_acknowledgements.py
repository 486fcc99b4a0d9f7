"""alert acknowledgements: who acknowledged a raised event, when, with what note

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-24

Three nullable columns on alert_events; existing events read as not acknowledged.
"""
import sqlalchemy as sa
from alembic import op

revision = '0006'
down_revision = '0005'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('alert_events') as batch:
        batch.add_column(sa.Column('acknowledged_at', sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column('acknowledged_by', sa.String(length=100), nullable=True))
        batch.add_column(sa.Column('acknowledgement_note', sa.String(length=500), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('alert_events') as batch:
        batch.drop_column('acknowledgement_note')
        batch.drop_column('acknowledged_by')
        batch.drop_column('acknowledged_at')
