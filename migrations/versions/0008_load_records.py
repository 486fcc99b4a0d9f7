"""load records: the declared load history of a component (SPEC §7)

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-24

One row per declared load: from ``cycles`` on, the component runs at ``value`` (a range of
``kind``, ``delta_sigma_mpa`` or ``delta_p_n``), with an optional stress ratio. At most one
record per component and cycle count; ``client_id`` (optional) makes a retried batch
idempotent. A new table only: nothing stored before changes.
"""
import sqlalchemy as sa
from alembic import op

revision = '0008'
down_revision = '0007'
branch_labels = None
depends_on = None

WITH_ID = sa.text('client_id IS NOT NULL')


def upgrade() -> None:
    op.create_table(
        'load_records',
        sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
        sa.Column('asset_id', sa.String(length=36), nullable=False),
        sa.Column('component_id', sa.String(length=64), nullable=False),
        sa.Column('client_id', sa.String(length=200), nullable=True),
        sa.Column('cycles', sa.Float(), nullable=False),
        sa.Column('kind', sa.String(length=16), nullable=False),
        sa.Column('value', sa.Float(), nullable=False),
        sa.Column('stress_ratio', sa.Float(), nullable=True),
        sa.Column('received_at', sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(['asset_id'], ['assets.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id'),
    )
    op.create_index('uq_load_record_cycles', 'load_records', ['asset_id', 'component_id', 'cycles'], unique=True)
    op.create_index('ix_load_record_client_id', 'load_records', ['asset_id', 'client_id'], unique=False,
                    sqlite_where=WITH_ID, postgresql_where=WITH_ID)


def downgrade() -> None:
    op.drop_index('ix_load_record_client_id', table_name='load_records')
    op.drop_index('uq_load_record_cycles', table_name='load_records')
    op.drop_table('load_records')
