"""log-structured sessions: a component's snapshot names the last record it holds and its platform

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-27

A measurement's transaction no longer rewrites the component's snapshot: the session is the
latest snapshot and the records after it, replayed. ``components`` gains ``snapshot_seq``
(the asset's last record the snapshot holds), ``snapshot_platform`` (where it was made) and
``rebuilt_on_other_platform``. Every snapshot stored before this revision was rewritten
with each write, so it holds all of its component's records: ``snapshot_seq`` starts at the
asset's last record, and its platform is unknown (NULL, read as this platform's).

Two measurement indexes change so that a reading touches fewer pages: the index on
``asset_id`` alone goes (``ix_measurement_seq`` starts with it and serves the same look-ups
and the foreign key), and ``ix_measurement_client_id`` keeps only readings sent with an id.
All changes are made in place (no table is copied).
"""
import sqlalchemy as sa
from alembic import op

revision = '0007'
down_revision = '0006'
branch_labels = None
depends_on = None

WITH_ID = sa.text('client_id IS NOT NULL')


def upgrade() -> None:
    # plain ALTER TABLE … ADD COLUMN: in place on SQLite too (a copy of ``components`` would drop the
    # old table, and with foreign keys on that would cascade to the parameter rows)
    op.add_column('components', sa.Column('snapshot_seq', sa.Integer(), server_default='0', nullable=False))
    op.add_column('components', sa.Column('snapshot_platform', sa.JSON(), nullable=True))
    op.add_column('components', sa.Column('rebuilt_on_other_platform', sa.Boolean(), server_default=sa.false(),
                                          nullable=False))
    op.execute(sa.text(
        'UPDATE components SET snapshot_seq = COALESCE('
        '(SELECT MAX(m.seq) FROM measurements m WHERE m.asset_id = components.asset_id), 0)'))
    op.drop_index('ix_measurements_asset_id', table_name='measurements')
    op.drop_index('ix_measurement_client_id', table_name='measurements')
    op.create_index('ix_measurement_client_id', 'measurements', ['asset_id', 'client_id'], unique=False,
                    sqlite_where=WITH_ID, postgresql_where=WITH_ID)


def downgrade() -> None:
    """The earlier code reads a snapshot as the whole session. A snapshot that records came after
    is therefore emptied, so that the earlier code finds it unreadable and rebuilds it from its
    measurements (its self-healing), with the count those give."""
    op.drop_index('ix_measurement_client_id', table_name='measurements')
    op.create_index('ix_measurement_client_id', 'measurements', ['asset_id', 'client_id'], unique=False)
    op.create_index('ix_measurements_asset_id', 'measurements', ['asset_id'], unique=False)
    live = ('FROM measurements m WHERE m.asset_id = components.asset_id AND m.component_id = components.id '
            'AND m.retracted_at IS NULL')
    op.execute(sa.text(
        f"UPDATE components SET state = :empty, n_measurements = (SELECT COUNT(*) {live}) "
        f"WHERE EXISTS (SELECT 1 {live} AND m.seq > components.snapshot_seq)"
    ).bindparams(sa.bindparam('empty', b'', type_=sa.LargeBinary())))
    with op.batch_alter_table('components', schema=None, recreate='never') as batch_op:  # in place
        batch_op.drop_column('rebuilt_on_other_platform')
        batch_op.drop_column('snapshot_platform')
        batch_op.drop_column('snapshot_seq')
