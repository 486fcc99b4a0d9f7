"""bad readings: how each measurement was applied, retractions and their audit records

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18

Every stored measurement was applied as it was, so existing rows get the treatment
``normal``; none is retracted. The unique (asset, component, cycles) constraint becomes a
unique index over the measurements that are not retracted, so a retracted reading's cycles
can be measured again. On SQLite that takes a copy of ``measurements`` (batch mode, which
copies only where SQLite cannot alter in place), safe with foreign keys on: no table refers
to it. PostgreSQL alters the table in place (a copy there would give the id column a new
sequence starting at 1). ``assets`` only gains a column, in place.
"""
import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None

LIVE = sa.text('retracted_at IS NULL')


def upgrade() -> None:
    with op.batch_alter_table('assets', schema=None) as batch_op:
        batch_op.add_column(sa.Column('retracted_measurements', sa.Integer(), server_default='0', nullable=False))

    with op.batch_alter_table('measurements', schema=None, recreate='auto') as batch_op:
        batch_op.add_column(sa.Column('treatment', sa.String(length=16), server_default='normal', nullable=False))
        batch_op.add_column(sa.Column('retracted_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.drop_constraint('uq_measurement_cycles', type_='unique')
    op.create_index('uq_measurement_live_cycles', 'measurements', ['asset_id', 'component_id', 'cycles'],
                    unique=True, sqlite_where=LIVE, postgresql_where=LIVE)
    op.create_index('ix_measurement_seq', 'measurements', ['asset_id', 'seq'], unique=False)

    op.create_table('measurement_changes',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('asset_id', sa.String(length=36), nullable=False),
    sa.Column('component_id', sa.String(length=64), nullable=False),
    sa.Column('seq', sa.Integer(), nullable=False),
    sa.Column('action', sa.String(length=16), nullable=False),
    sa.Column('before', sa.JSON(), nullable=False),
    sa.Column('after', sa.JSON(), nullable=True),
    sa.Column('tenant', sa.String(length=100), nullable=False),
    sa.Column('key_name', sa.String(length=100), nullable=False),
    sa.Column('changed_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['asset_id'], ['assets.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    op.create_index('ix_measurement_changes_asset', 'measurement_changes', ['asset_id', 'seq'], unique=False)


def downgrade() -> None:
    """Drops the audit records, the retracted measurements and the new columns; the unique
    constraint comes back over what is left."""
    op.drop_index('ix_measurement_changes_asset', table_name='measurement_changes')
    op.drop_table('measurement_changes')
    op.execute(sa.text('DELETE FROM measurements WHERE retracted_at IS NOT NULL'))
    op.drop_index('ix_measurement_seq', table_name='measurements')
    op.drop_index('uq_measurement_live_cycles', table_name='measurements')
    with op.batch_alter_table('measurements', schema=None, recreate='auto') as batch_op:
        batch_op.drop_column('retracted_at')
        batch_op.drop_column('treatment')
        batch_op.create_unique_constraint('uq_measurement_cycles', ['asset_id', 'component_id', 'cycles'])
    with op.batch_alter_table('assets', schema=None, recreate='never') as batch_op:
        batch_op.drop_column('retracted_measurements')
