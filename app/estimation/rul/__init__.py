"""Remaining useful life: when each particle's crack reaches a_crit, and the summary of it (SPEC §4.3, §7.4).

- :mod:`~app.estimation.rul.hitting`: hitting times at the creation load, by quadrature or simulated;
- :mod:`~app.estimation.rul.forecast`: how a method's disturbance is carried forward over the life;
- :mod:`~app.estimation.rul.under_duty`: hitting times under a future duty, block by block;
- :mod:`~app.estimation.rul.distribution`: the weighted sample of hitting times, and a series system's;
- :mod:`~app.estimation.rul.summary`: the JSON-ready summary of that sample (semantics in docs/rul.md).

Import from the modules; the package re-exports nothing.
"""
