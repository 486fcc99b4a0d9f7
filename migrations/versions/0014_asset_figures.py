"""the overview's figures kept across restarts

Revision ID: 0014
Revises: 0013
Create Date: 2026-12-25

``asset_figures``: each asset's overview figures (GET /v1/assets/summary) at the version they were
computed for, with the code and platform that computed them, so a restarted worker reads them rather
than restoring and computing every asset (docs/ui.md). Empty at first: filled as summaries are read.
"""
import sqlalchemy as sa
from alembic import op

revision = '0014'
down_revision = '0013'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'asset_figures',
        sa.Column('asset_id', sa.String(length=36), nullable=False),
        sa.Column('version', sa.Integer(), nullable=False),
        sa.Column('engine', sa.String(length=200), nullable=False),
        sa.Column('payload', sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(['asset_id'], ['assets.id'], ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('asset_id'),
    )


def downgrade() -> None:
    op.drop_table('asset_figures')
