"""system revisions: a system is versioned, every revision kept (SPEC §8.1)

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-26

``PUT /v1/systems/{id}`` stores a new full definition as the next revision. The ``systems`` row
keeps the current revision (its number in the new column ``revision``); ``system_revisions``
holds every revision, the current one too, with what changed from the one before (``changes``,
null for revision 1). Every system stored before becomes revision 1 of itself, written here from
its row. Going back drops the table and the column; the rows keep their current revision.
"""
import sqlalchemy as sa
from alembic import op

revision = '0010'
down_revision = '0009'
branch_labels = None
depends_on = None

SYSTEMS = sa.table(
    "systems", sa.column("id", sa.String), sa.column("definition", sa.JSON), sa.column("coupling", sa.JSON),
    sa.column("graph", sa.JSON), sa.column("n_units", sa.Integer), sa.column("n_couplings", sa.Integer),
    sa.column("created_at", sa.DateTime(timezone=True)),
)
COLUMNS = ("system_id", "revision", "definition", "coupling", "graph", "n_units", "n_couplings", "created_at")


def upgrade() -> None:
    op.add_column('systems', sa.Column('revision', sa.Integer(), server_default='1', nullable=False))
    revisions = op.create_table(
        'system_revisions',
        sa.Column('system_id', sa.String(length=36), nullable=False),
        sa.Column('revision', sa.Integer(), nullable=False),
        sa.Column('definition', sa.JSON(), nullable=False),
        sa.Column('coupling', sa.JSON(), nullable=False),
        sa.Column('graph', sa.JSON(), nullable=False),
        sa.Column('n_units', sa.Integer(), nullable=False),
        sa.Column('n_couplings', sa.Integer(), nullable=False),
        sa.Column('changes', sa.JSON(), nullable=True),
        sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(['system_id'], ['systems.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('system_id', 'revision'),
    )
    current = sa.select(SYSTEMS.c.id, sa.literal(1, sa.Integer), SYSTEMS.c.definition, SYSTEMS.c.coupling,
                        SYSTEMS.c.graph, SYSTEMS.c.n_units, SYSTEMS.c.n_couplings, SYSTEMS.c.created_at)
    op.execute(revisions.insert().from_select(list(COLUMNS), current))


def downgrade() -> None:
    op.drop_table('system_revisions')
    with op.batch_alter_table('systems', schema=None, recreate='never') as batch_op:  # in place
        batch_op.drop_column('revision')
