"""Fleet learning: a population prior and noise levels fitted from a fleet's members (SPEC §6).

One module per step of a fit, and what a member does with the answer:

- :mod:`~app.estimation.fleet.fit`: :func:`~app.estimation.fleet.fit.fit_fleet`, the four steps in order,
  and the answer (:class:`~app.estimation.fleet.fit.FleetFit`);
- :mod:`~app.estimation.fleet.settings`: what a fit is asked for, and the fewest members it needs;
- :mod:`~app.estimation.fleet.component`: step 1, one member's least-squares Paris constants;
- :mod:`~app.estimation.fleet.population`: step 2, the population by random effects (REML);
- :mod:`~app.estimation.fleet.noise` and :mod:`~app.estimation.fleet.likelihood`: step 3, the noise levels;
- :mod:`~app.estimation.fleet.correction`: the optional shared model-form correction g(a);
- :mod:`~app.estimation.fleet.validation`: step 4, the cross-fitted check of the fit on its own members;
- :mod:`~app.estimation.fleet.member`: what a new member copies from a stored fit.

Import from the modules; the package re-exports nothing.
"""
