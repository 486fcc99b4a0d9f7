"""component parameter snapshots apart from the estimator state

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15

Every existing component gets a row with an empty digest and snapshot: its
state still holds its parameters (format 3), and its first write stores them
here (no stored digest equals a real one).
"""
import sqlalchemy as sa
from alembic import op

revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('component_parameters',
    sa.Column('asset_id', sa.String(length=36), nullable=False),
    sa.Column('component_id', sa.String(length=64), nullable=False),
    sa.Column('digest', sa.String(length=64), nullable=False),
    sa.Column('snapshot', sa.LargeBinary(), nullable=False),
    sa.ForeignKeyConstraint(['asset_id', 'component_id'], ['components.asset_id', 'components.id'],
                            ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('asset_id', 'component_id')
    )
    components = sa.table('components', sa.column('asset_id'), sa.column('id'))
    parameters = sa.table('component_parameters', sa.column('asset_id'), sa.column('component_id'),
                          sa.column('digest'), sa.column('snapshot', sa.LargeBinary()))
    op.execute(parameters.insert().from_select(
        ['asset_id', 'component_id', 'digest', 'snapshot'],
        sa.select(components.c.asset_id, components.c.id, sa.literal(''), sa.literal(b'', sa.LargeBinary()))))


def downgrade() -> None:
    """The states written since the upgrade need their parameters: after a downgrade, rebuild
    every asset's sessions from its stored measurements (POST /v1/assets/{id}/replay)."""
    op.drop_table('component_parameters')
