/* Resonance dashboard: fleets (docs/fleets.md). The fleet list on the overview page, and a
 * fleet's page: its latest fit (the prior a new member copies, the noise levels, the check on
 * its own members, every member's Paris constants) and a button that fits it again.
 * Uses the helpers ui.js exports (window.ResonanceUI); plain browser JavaScript, no build step. */
(function () {
  "use strict";
  var UI = window.ResonanceUI, C = window.Charts, esc = C.esc;
  var body = document.body;
  /* the 95 % region of a bivariate normal: squared radius of the chi-square(2) 0.95 quantile */
  var CHI2_2_95 = 5.991464547107979;

  function fleetLink(name) {
    return '<a href="/ui/fleets/' + encodeURIComponent(name) + '">' + esc(name) + "</a>";
  }
  function day(iso) { return iso ? esc(iso.slice(0, 16).replace("T", " ")) + " UTC" : "–"; }
  function sig(v, digits) { return v == null ? "–" : (+v.toPrecision(digits || 4)).toString(); }

  /* ---------- the overview page's fleet list ---------- */
  function loadFleetList() {
    var box = document.getElementById("fleets");
    if (!box) return Promise.resolve();
    return UI.getAll("/v1/fleets").then(function (r) {
      if (!r.ok) { box.innerHTML = '<p class="error">' + esc(UI.problem(r)) + "</p>"; return; }
      if (!r.data.items.length) {
        box.innerHTML = '<p class="muted" id="no-fleets">No fleets yet — give nominally identical assets a ' +
          '<code>"fleet": "&lt;name&gt;"</code> label, then fit its prior from their readings ' +
          "(<code>POST /v1/fleets/{name}/prior</code>, docs/fleets.md).</p>";
        return;
      }
      box.innerHTML = '<table class="data" id="fleets-table"><thead><tr><th scope="col">fleet</th>' +
        '<th scope="col" class="num">assets</th><th scope="col" class="num">components</th>' +
        '<th scope="col" class="num">readings</th><th scope="col">latest fit</th></tr></thead><tbody>' +
        r.data.items.map(function (f) {
          return '<tr data-fleet-row="' + esc(f.name) + '"><td>' + fleetLink(f.name) + '</td><td class="num">' + f.n_assets +
            '</td><td class="num">' + f.n_components + '</td><td class="num">' + UI.cyc(f.n_measurements) + "</td><td>" +
            (f.latest_fit ? day(f.latest_fit.finished_at) : '<span class="muted">not fitted</span>') + "</td></tr>";
        }).join("") + "</tbody></table>";
    });
  }

  /* ---------- a fleet's page ---------- */
  function fleetFitPage() {
    var name = body.dataset.fleetName;
    var root = document.getElementById("fleet");
    document.title = "Fleet " + name + " · Resonance";
    return Promise.all([UI.getAll("/v1/fleets"), UI.api("/v1/fleets/" + encodeURIComponent(name) + "/prior"),
                        UI.getAll("/v1/assets/summary")]).then(function (res) {
      var list = res[0], prior = res[1], summary = res[2];
      if (!list.ok) { root.innerHTML = '<p class="error">' + esc(UI.problem(list)) + "</p>"; return; }
      var counts = list.data.items.filter(function (f) { return f.name === name; })[0];
      if (!counts) { UI.notFound("This fleet"); return; }
      if (!prior.ok && prior.status !== 404) { root.innerHTML = '<p class="error">' + esc(UI.problem(prior)) + "</p>"; return; }
      root.innerHTML = header(name, counts) + (prior.ok ? fitContent(prior.data, summary.ok ? summary.data.items : null) :
        '<div class="empty" id="not-fitted"><p><strong>Not fitted yet.</strong> “Fit now” fits the population prior and ' +
        "noise levels from the stored readings of the fleet's components (at least 3 usable ones).</p></div>");
      document.getElementById("fit-now").onclick = function () { fitNow(name); };
    });
  }

  function header(name, counts) {
    return "<h1>Fleet " + esc(name) + '</h1><p class="lead">The population prior and noise levels learned from the ' +
      "stored readings of the fleet's components (SPEC §6). A component created with " +
      '<code>"prior": {"from_fleet": "' + esc(name) + '", "crack_m": {…}}</code> copies the latest fit; a refit never ' +
      'changes an existing component.</p><p class="muted" data-slot="counts">' + counts.n_assets + " assets, " +
      counts.n_components + " components, " + UI.cyc(counts.n_measurements) + " readings stored.</p>" +
      '<div class="toolbar"><button type="button" class="primary" id="fit-now">Fit now</button>' +
      '<span class="status" id="fit-status" role="status" aria-live="polite"></span></div>';
  }

  /* POST a fit; a background fit (202) is polled at its Location until it ends */
  function fitNow(name) {
    var status = document.getElementById("fit-status"), button = document.getElementById("fit-now");
    button.disabled = true;
    status.textContent = "fitting…";
    function done(text) { status.textContent = text; button.disabled = false; }
    function poll(location) {
      return UI.api(location).then(function (r) {
        if (!r.ok) return done(UI.problem(r));
        if (r.data.status === "running") {
          return new Promise(function (ok) { setTimeout(ok, 1000); }).then(function () { return poll(location); });
        }
        if (r.data.status === "failed") return done("the fit failed: " + (r.data.error || "see the service log"));
        return fleetFitPage();
      });
    }
    UI.api("/v1/fleets/" + encodeURIComponent(name) + "/prior", { method: "POST" }).then(function (r) {
      if (r.status === 202) return poll("/v1/fleets/" + encodeURIComponent(name) + "/prior/fits/" + encodeURIComponent(r.data.id));
      if (!r.ok) return done(UI.problem(r));
      return fleetFitPage();
    });
  }

  function fitContent(fit, assets) {
    var s = fit.settings || {};
    var given = (fit.members || []).length;
    return '<p data-slot="fit-summary">Fit <code>' + esc(fit.id.slice(0, 8)) + "</code> of " + day(fit.finished_at) + ": " +
      fit.n_components + " of " + given + " components used, " + UI.cyc(fit.n_measurements) + " readings; noise levels " +
      (s.tune_noise === false ? "not fitted (defaults)" : "fitted by maximum likelihood") + "; model-form correction " +
      esc(s.rate_correction || "none") + '. <a href="/v1/fleets/' + encodeURIComponent(fit.fleet) + '/prior">JSON</a></p>' +
      '<div class="charts"><div class="chart" data-slot="constants">' + constantsChart(fit) + "</div>" +
      '<div class="chart" data-slot="prior">' + priorTable(fit) + noiseTable(fit.noise || {}) + "</div></div>" +
      checkTable(fit.scores, fit.coverage_warn_below) + membersTable(fit, assets) + correctionLine(fit.rate_correction);
  }

  /* points on the boundary of the 95 % region of N(mean, cov) */
  function ellipse(mean, cov) {
    var a = cov[0][0], b = cov[0][1], c = cov[1][1];
    var l00 = Math.sqrt(a), l10 = b / l00, l11 = Math.sqrt(Math.max(c - l10 * l10, 0));
    var r = Math.sqrt(CHI2_2_95), out = [];
    for (var k = 0; k <= 96; k++) {
      var t = 2 * Math.PI * k / 96, z0 = r * Math.cos(t), z1 = r * Math.sin(t);
      out.push([mean[0] + l00 * z0, mean[1] + l10 * z0 + l11 * z1]);
    }
    return out;
  }

  function constantsChart(fit) {
    var pts = fit.per_component.map(function (p) { return [p.log10_c, p.m]; });
    var keys = fit.per_component.map(function (p) { return p.key; });
    return "<h3>Paris constants of the members</h3>" + C.xy({
      id: "constants", chart: "fleet-constants", width: 560, height: 320,
      alt: "Each member's fitted (log10 C, m), " + pts.length + " members, with the 95 % region of the prior a new member " +
        "copies (mean log10 C " + sig(fit.mean[0]) + ", m " + sig(fit.mean[1]) + ", correlation " + sig(corr(fit.cov), 3) + ").",
      x: { label: "log10 C (C in m/cycle, ΔK in MPa√m)" }, y: { label: "Paris exponent m" },
      layers: [{ type: "line", series: "prior-region-95", points: ellipse(fit.mean, fit.cov), stroke: "#b3261e", width: 1.6 },
               { type: "points", series: "members", points: pts, r: 3.5,
                 tip: function (p, i) { return keys[i] + ": log10 C " + sig(p[0]) + ", m " + sig(p[1]); } },
               { type: "points", series: "prior-mean", points: [fit.mean], r: 5, fill: "#b3261e",
                 tip: function (p) { return "prior mean: log10 C " + sig(p[0]) + ", m " + sig(p[1]); } }],
      legend: [{ kind: "point", label: "member's own fit" }, { color: "#b3261e", label: "new member's prior, 95 %" }]
    }) + C.table("Members' constants (table)", ["member", "log10 C", "m"],
                  fit.per_component.map(function (p) { return [p.key, p.log10_c, p.m]; }));
  }

  function corr(cov) { return cov[0][1] / Math.sqrt(cov[0][0] * cov[1][1]); }

  function priorTable(fit) {
    var sd = function (cov, i) { return Math.sqrt(cov[i][i]); };
    var pop = fit.population_cov, plain = (fit.noise || {}).without_disturbance;
    return '<h3>The prior a new member copies</h3><table class="data" id="prior-table"><thead><tr><th scope="col"></th>' +
      '<th scope="col" class="num">log10 C</th><th scope="col" class="num">m</th><th scope="col" class="num">correlation</th>' +
      '</tr></thead><tbody><tr><th scope="row">mean</th><td class="num">' + sig(fit.mean[0]) + '</td><td class="num">' +
      sig(fit.mean[1]) + '</td><td></td></tr><tr><th scope="row">sd (new member)</th><td class="num">' + sig(sd(fit.cov, 0), 3) +
      '</td><td class="num">' + sig(sd(fit.cov, 1), 3) + '</td><td class="num">' + sig(corr(fit.cov), 3) + "</td></tr>" +
      (pop ? '<tr><th scope="row">sd (population)</th><td class="num">' + sig(sd(pop, 0), 3) + '</td><td class="num">' +
        sig(sd(pop, 1), 3) + '</td><td class="num">' + sig(fit.correlation, 3) + "</td></tr>" : "") +
      (plain && plain.mean ? '<tr data-row="without-disturbance"><th scope="row">mean, sd (<code>pf</code>, <code>pf_mh</code>, ' +
        '<code>resample_move</code> members)</th><td class="num">' + sig(plain.mean[0]) + " ± " + sig(sd(plain.cov, 0), 3) +
        '</td><td class="num">' + sig(plain.mean[1]) + " ± " + sig(sd(plain.cov, 1), 3) + '</td><td class="num">' +
        sig(corr(plain.cov), 3) + "</td></tr>" : "") + "</tbody></table>";
  }

  function noiseTable(n) {
    var d = n.disturbance || {}, w = n.without_disturbance || {};
    var row = function (label, value, note) {
      return '<tr><th scope="row">' + label + '</th><td class="num">' + value + "</td><td>" + (note || "") + "</td></tr>";
    };
    var verdict = d.supported === undefined ? "not tested" :
      (d.supported ? "kept" : "dropped") + " (log-likelihood gain " + sig(d.log_likelihood_gain, 3) + " for " + d.parameters +
      " parameters; fitted sd " + sig(d.fitted_scale, 3) + ", memory " + UI.cyc(d.fitted_memory_cycles) + " cycles)";
    return '<h3>Noise levels</h3><table class="data" id="noise-table"><tbody>' +
      row("measurement noise σ<sub>v</sub>", UI.mm(n.measurement_noise_m)) +
      row("process noise σ<sub>w</sub>", sig(n.process_noise, 3), "per " + UI.cyc(n.reference_cycles) + " cycles") +
      row("disturbance sd τ", sig(n.disturbance_scale, 3), n.disturbance_memory_cycles ? "memory " +
        UI.cyc(n.disturbance_memory_cycles) + " cycles (mean-reverting)" : "none") +
      row("disturbance test", "", esc(verdict)) +
      (w.process_noise != null ? row("without a disturbance", sig(w.process_noise, 3),
        "σ<sub>w</sub> of <code>pf</code>, <code>pf_mh</code>, <code>resample_move</code> members (σ<sub>v</sub> " +
        UI.mm(w.measurement_noise_m) + ")") : "") +
      "</tbody></table>";
  }

  /* warn: the service's threshold (the fit's coverage_warn_below): a stage covering fewer members is flagged */
  function checkTable(scores, warn) {
    if (!scores || !scores.length) return "";
    var low = scores.filter(function (x) { return x.coverage_90 < warn; });
    return '<h2>Check on its own members</h2><p class="muted">Each scored member tracked from its first reading with a prior ' +
      "fitted without it (docs/fleets.md, section 4): how well the fit would have served it.</p>" +
      (low.length ? '<p class="warn" id="check-warning">The 90 % intervals covered fewer than ' + Math.round(100 * warn) +
        " % of the scored members at " + low.map(function (x) { return Math.round(100 * x.stage) + " %"; }).join(", ") +
        " of life: its intervals are likely too narrow for a new member as well (more members, or longer records, help).</p>" : "") +
      '<table class="data" id="check-table"><thead><tr><th scope="col" class="num">stage of life</th>' +
      '<th scope="col" class="num">members</th><th scope="col" class="num">median |error| / RUL</th>' +
      '<th scope="col" class="num">90 % coverage</th><th scope="col" class="num">median width / RUL</th>' +
      '<th scope="col" class="num">interval score / RUL</th></tr></thead><tbody>' +
      scores.map(function (x) {
        return '<tr><td class="num">' + Math.round(100 * x.stage) + ' %</td><td class="num">' + x.members + '</td><td class="num">' +
          UI.pct(x.median_relative_error) + '</td><td class="num' + (x.coverage_90 < warn ? " risk-high" : "") + '">' +
          sig(x.coverage_90, 2) + '</td><td class="num">' + sig(x.median_relative_width, 3) + '</td><td class="num">' +
          sig(x.mean_relative_interval_score, 3) + "</td></tr>";
      }).join("") + "</tbody></table>";
  }

  /* the members by asset name, ranked by risk: the component's RUL 5 % quantile now (GET /v1/assets/summary),
   * first to fail on top; members without a figure (never inspected, or an asset gone) last, by name */
  function membersTable(fit, assets) {
    var used = {};
    fit.per_component.forEach(function (p) { used[p.key] = p; });
    var excluded = {};
    (fit.excluded || []).forEach(function (e) { excluded[e.key] = e.reason; });
    var byId = {};
    (assets || []).forEach(function (a) { byId[a.asset_id] = a; });
    var ranked = (fit.members || []).map(function (mem) {
      var a = byId[mem.asset_id], comp = a && a.components.filter(function (c) { return c.id === mem.component_id; })[0];
      return { mem: mem, name: a ? a.name : null, q05: comp && comp.inspected ? comp.rul_q05_cycles : null };
    });
    ranked.sort(function (x, y) {
      if ((x.q05 == null) !== (y.q05 == null)) return x.q05 == null ? 1 : -1;
      if (x.q05 != null && x.q05 !== y.q05) return x.q05 - y.q05;
      return String(x.name || x.mem.asset_id).localeCompare(String(y.name || y.mem.asset_id), "en", { numeric: true }) ||
        x.mem.component_id.localeCompare(y.mem.component_id) || (x.mem.life || 1) - (y.mem.life || 1);
    });
    var rows = ranked.map(function (row, i) {
      var mem = row.mem, p = used[mem.key];
      var label = row.name != null ? esc(row.name) : '<span class="muted">' + esc(mem.asset_id.slice(0, 8)) + " (not found)</span>";
      var link = '<a href="/ui/assets/' + encodeURIComponent(mem.asset_id) + '">' + label + "</a> / " + esc(mem.component_id) +
        ((mem.life || 1) > 1 ? ' <span class="muted">life ' + mem.life + "</span>" : "");
      var risk = '<td class="num" data-slot="member-q05">' + (row.q05 != null ? UI.cyc(row.q05) : '<span class="muted">–</span>') + "</td>";
      var head = '<tr data-member="' + esc(mem.key) + '" data-rank="' + (i + 1) + '"' + (p ? "" : ' class="excluded"') + "><td>" + link + "</td>" + risk;
      if (!p) {
        return head + '<td class="num">' + mem.n_measurements + '</td><td colspan="4" class="muted">left out: ' +
          esc(excluded[mem.key] || "not used") + "</td></tr>";
      }
      var sd = function (k) { return Math.sqrt(p.cov[k][k]); };
      return head + '<td class="num">' + p.n_measurements + '</td><td class="num">' +
        sig(p.log10_c) + ' ± ' + sig(sd(0), 2) + '</td><td class="num">' + sig(p.m) + " ± " + sig(sd(1), 2) + '</td><td class="num">' +
        UI.mm(p.rms_residual_m) + '</td><td class="num">' + sig(p.residual_lag1_autocorrelation, 2) + "</td></tr>";
    });
    return '<h2>Members</h2><p class="muted">By asset name, the first to fail on top: ranked by the component\'s RUL 5 % ' +
      "quantile now (cycles); members never inspected last.</p>" +
      '<div class="scroll"><table class="data" id="members-table"><thead><tr><th scope="col">asset / component</th>' +
      '<th scope="col" class="num">RUL 5 % now</th>' +
      '<th scope="col" class="num">readings</th><th scope="col" class="num">log10 C ± sd</th>' +
      '<th scope="col" class="num">m ± sd</th><th scope="col" class="num">rms residual</th>' +
      '<th scope="col" class="num">residual lag-1 autocorrelation</th>' +
      "</tr></thead><tbody>" + rows.join("") + "</tbody></table></div>";
  }

  function correctionLine(g) {
    if (!g) return "";
    return '<p class="muted" data-slot="rate-correction">Model-form correction g(a) (in ' + esc(g.variable) + "), " +
      g.knots_m.length + " knots from " + UI.mm(g.knots_m[0]) + " to " + UI.mm(g.knots_m[g.knots_m.length - 1]) +
      ", values from " + sig(Math.min.apply(null, g.values), 3) + " to " + sig(Math.max.apply(null, g.values), 3) + ".</p>";
  }

  UI.pages["fleet-fit"] = fleetFitPage;
  UI.also.fleet = (UI.also.fleet || []).concat([loadFleetList]);
})();
