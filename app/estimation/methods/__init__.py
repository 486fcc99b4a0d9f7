"""The five estimation methods on top of the filter core (SPEC §4 table), one module each.

Every method runs the same bootstrap step (:meth:`~app.estimation.methods.base.Method.step`): Paris
transition, measurement update, ESS-triggered resampling followed by the Liu–West
kernel (resampling duplicates parameter values, the kernel makes them distinct
again; between resamplings the parameters stay as they are).  They differ in
hooks:

- ``pf``: nothing added, u = 0.
- ``pf_mh``: resamples at every step with the Metropolis resampler.
- ``pf_upi``: u is a per-particle random walk, u_i += σ_u·√(ΔN/ΔN_ref)·z.
- ``coupling_aware``: each step uses u_i = û + δ_i with a per-particle
  deviation δ_i ← ρ·δ_i + σ_u·√(ΔN/ΔN_ref)·z that decays like the EM memory,
  moves the worst particles by WOA after the prediction (the rate-level part
  of a move goes into δ_i), and after the update runs recursive EM on the
  residuals r_i = ln(Δa_i/g_i) of the particles WOA did not move.  With
  σ_u = 0 it is exactly ``pf`` (no jitter, no WOA, no EM, same random stream),
  unless ``em.prior_scale`` gives the EM a prior of its own: then EM and WOA run
  and the deviations get no random kick.
- ``resample_move``: no Liu–West kernel (the parameters are static); after
  each resampling one random-walk Metropolis–Hastings move per particle on
  (log10 C, m) that leaves p(θ | crack path) invariant (see ``ResampleMove``).

Modules: :mod:`~app.estimation.methods.base` (``Method``, the step and its hooks; ``pf``),
:mod:`~app.estimation.methods.pf_variants` (``pf_mh``, ``pf_upi``),
:mod:`~app.estimation.methods.coupling_aware`, :mod:`~app.estimation.methods.resample_move`,
and :mod:`~app.estimation.methods.registry` (``METHODS``, ``make_method``).  Import from the
modules; the package re-exports nothing.
"""
