"""life records: reconfigurations and renewals of a component (SPEC §8)

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-25

One row per life event of a component, applied between two of its readings like a reading:
``kind`` is ``reconfiguration`` (a system revision's or a rebinding's new particle count and
disturbance scale) or ``renewal`` (a repair or replacement starting life ``life``).
``after_cycles`` is the component's last reading the record follows (null: it precedes every
reading); ``details`` holds what the record says. Components gain ``initial`` (the particle
count, disturbance scale and unit they were created with, once a record has changed them;
null until then) and ``unit_removed`` (a revision removed the unit they are bound to). Nothing
stored before changes.
"""
import sqlalchemy as sa
from alembic import op

revision = '0011'
down_revision = '0010'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'life_records',
        sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
        sa.Column('asset_id', sa.String(length=36), nullable=False),
        sa.Column('component_id', sa.String(length=64), nullable=False),
        sa.Column('kind', sa.String(length=16), nullable=False),
        sa.Column('cycles', sa.Float(), nullable=False),
        sa.Column('after_cycles', sa.Float(), nullable=True),
        sa.Column('life', sa.Integer(), nullable=False),
        sa.Column('details', sa.JSON(), nullable=False),
        sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(['asset_id'], ['assets.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('id'),
    )
    op.create_index('ix_life_records_component', 'life_records', ['asset_id', 'component_id', 'id'])
    op.add_column('components', sa.Column('initial', sa.JSON(), nullable=True))
    op.add_column('components', sa.Column('unit_removed', sa.Boolean(), server_default=sa.false(), nullable=False))


def downgrade() -> None:
    with op.batch_alter_table('components', schema=None, recreate='never') as batch:  # in place
        batch.drop_column('unit_removed')
        batch.drop_column('initial')
    op.drop_index('ix_life_records_component', table_name='life_records')
    op.drop_table('life_records')
