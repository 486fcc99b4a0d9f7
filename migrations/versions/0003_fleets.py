"""fleets: labels on assets and components, prior provenance, stored fleet fits (SPEC §6)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18

Existing assets and components get no fleet label and no prior source (NULL).
The columns are added in batch mode, which on SQLite adds them in place (no
table copy is needed for a nullable column) and on PostgreSQL is a plain ALTER.
"""
import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('assets', schema=None) as batch_op:
        batch_op.add_column(sa.Column('fleet', sa.String(length=64), nullable=True))

    with op.batch_alter_table('components', schema=None) as batch_op:
        batch_op.add_column(sa.Column('fleet', sa.String(length=64), nullable=True))
        batch_op.add_column(sa.Column('prior_source', sa.JSON(), nullable=True))
        batch_op.create_index(batch_op.f('ix_components_fleet'), ['fleet'], unique=False)

    op.create_table('fleet_fits',
    sa.Column('id', sa.String(length=36), nullable=False),
    sa.Column('tenant', sa.String(length=100), nullable=False),
    sa.Column('fleet', sa.String(length=64), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('settings', sa.JSON(), nullable=False),
    sa.Column('result', sa.JSON(), nullable=True),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('n_components', sa.Integer(), nullable=False),
    sa.Column('n_measurements', sa.Integer(), nullable=False),
    sa.Column('members', sa.JSON(), nullable=False),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('fleet_fits', schema=None) as batch_op:
        batch_op.create_index('ix_fleet_fits_tenant_fleet', ['tenant', 'fleet', 'status'], unique=False)


def downgrade() -> None:
    """Drops the fits and the labels. Columns are dropped in place (``recreate="never"``: SQLite
    3.35+ has ``DROP COLUMN``): copying ``assets`` or ``components`` to a new table would drop
    the old one, and with foreign keys on that cascades to every row referring to it."""
    with op.batch_alter_table('fleet_fits', schema=None) as batch_op:
        batch_op.drop_index('ix_fleet_fits_tenant_fleet')

    op.drop_table('fleet_fits')
    with op.batch_alter_table('components', schema=None, recreate='never') as batch_op:
        batch_op.drop_index(batch_op.f('ix_components_fleet'))
        batch_op.drop_column('prior_source')
        batch_op.drop_column('fleet')

    with op.batch_alter_table('assets', schema=None, recreate='never') as batch_op:
        batch_op.drop_column('fleet')
