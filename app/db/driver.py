"""Statements run on the driver's own cursor, for the write phase of every measurement (SPEC §5).

Each applied measurement ends in the same four or five small statements
(bump the asset's version, store the snapshot, the raw measurement and its
history row). Through SQLAlchemy Core, every execution builds an execution
context, processes its parameters and wraps a result: about 0.15 ms of
Python each, several times what SQLite itself spends on them, and on a
service that answers a measurement in a few milliseconds that is a fifth of
its CPU. Here a Core statement is compiled once per dialect by SQLAlchemy
(the SQL text in the driver's parameter style, and the order of its
parameters) and run with the DB-API cursor's ``execute``/``executemany``,
each value converted by its column type's own bind processor, so what is
stored is byte for byte what the same statement through Core would store.

:func:`driver_transaction` runs a function in one transaction of a pooled
DB-API connection (the pool's pre-ping and connect hooks still apply);
:func:`driver_cursor` gives the cursor of a Core connection's transaction, for
a caller that read in it and now writes.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, cast

from sqlalchemy import ClauseElement, Insert, Table, bindparam, insert
from sqlalchemy.engine import Connection, Dialect, Engine
from sqlalchemy.sql.compiler import SQLCompiler


def insert_all_columns(table: Table) -> Insert:
    """An INSERT of every column of ``table`` but its autoincrement key, each bound by the
    column's name (so no column default runs: every value is given)."""
    return insert(table).values({c.name: bindparam(c.name, type_=c.type)
                                 for c in table.columns if c is not table.autoincrement_column})


class DriverStatement:
    """A Core statement compiled for one dialect, run on a DB-API cursor.

    :meth:`parameters` turns a mapping from bind names to Python values (as for
    ``Connection.execute``; every bind of the statement must be given) into the
    driver's parameters, which :meth:`run` and :meth:`run_many` execute.
    """

    def __init__(self, statement: ClauseElement, dialect: Dialect) -> None:
        compiled = cast(SQLCompiler, statement.compile(dialect=dialect))
        if compiled.positional:
            names = list(compiled.positiontup or ())
        else:
            names = list(compiled.binds)
        self.sql = compiled.string
        self.positional = compiled.positional
        self.names = tuple(names)
        # Keys the driver sees: escaped names where SQLAlchemy had to escape one.
        escaped = getattr(compiled, "escaped_bind_names", None) or {}
        self.keys = tuple(escaped.get(name, name) for name in names)
        self.processors = tuple(compiled.binds[name].type.dialect_impl(dialect).bind_processor(dialect)
                                for name in names)

    def parameters(self, values: Mapping[str, Any]) -> tuple | dict:
        """The driver's parameters for one set of values (a tuple or a dict by paramstyle)."""
        try:
            row = [values[name] if proc is None else proc(values[name])
                   for name, proc in zip(self.names, self.processors, strict=True)]
        except KeyError as exc:
            raise ValueError(f"no value for the statement's parameter {exc.args[0]!r}") from None
        return tuple(row) if self.positional else dict(zip(self.keys, row, strict=True))

    def run(self, cursor: Any, parameters: tuple | dict) -> int:
        """Run once with parameters made by :meth:`parameters`; the rows it matched (rowcount).

        Making the parameters apart lets a caller do that work before it takes a lock
        the statement needs (the write turn), and hold the lock for the database alone.
        """
        cursor.execute(self.sql, parameters)
        return cursor.rowcount

    def run_many(self, cursor: Any, rows: Sequence[tuple | dict]) -> None:
        """:meth:`run` once per row of parameters (nothing for none)."""
        if rows:
            cursor.executemany(self.sql, rows)


@contextmanager
def driver_transaction(engine: Engine) -> Iterator[Any]:
    """A DB-API cursor in a transaction of a pooled connection: committed if the block
    returns, rolled back if it raises; the connection goes back to the pool either way."""
    raw = engine.raw_connection()
    try:
        cursor = raw.cursor()
        try:
            yield cursor
        finally:
            cursor.close()
        raw.commit()
    except BaseException:
        raw.rollback()
        raise
    finally:
        raw.close()


def driver_cursor(conn: Connection) -> Any:
    """A DB-API cursor on the connection (and in the transaction) of a Core ``conn``."""
    return conn.connection.cursor()
