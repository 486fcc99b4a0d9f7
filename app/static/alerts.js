/* Resonance dashboard: alerts (docs/alerts.md, docs/ui.md "Alerts"). The open alerts, grouped by asset
 * and worst first, on the overview, the asset page and the alerts page; the alerts page's rules
 * (create, disable, delete), its event feed (live) and each webhook's deliveries. Everything comes
 * from the public API with the caller's key; conditions and values are shown in words and in the
 * charts' units (cracks in mm, lives in cycles). Uses window.ResonanceUI; plain JavaScript, no build. */
(function () {
  "use strict";
  var UI = window.ResonanceUI, C = window.Charts, esc = C.esc;
  var body = document.body;
  /* asset groups per page of open alerts; feed rows shown at first (more on asking) and kept in memory;
   * deliveries listed per webhook; how often the feed is polled and relative times are redrawn */
  var GROUPS_PER_PAGE = 10, FEED_SHOWN = 50, FEED_KEPT = 500, DELIVERIES_SHOWN = 20, POLL_MS = 2000, TICK_MS = 30000;
  var EVENT_WORDS = {
    forced: "a reading is forced", robust: "a reading is an outlier (applied robustly)",
    degenerate: "the filter degenerates", rate_shift: "an undeclared growth-rate shift is detected",
    rebuilt: "the asset is rebuilt"
  };

  /* ---------- words and units ---------- */
  /* metres as mm, four significant digits, at least one decimal: 0.03 → "30.0 mm", 0.01005 → "10.05 mm" */
  function mm(m) {
    if (m == null || !isFinite(m)) return "–";
    var s = (m * 1000).toPrecision(4);
    if (s.indexOf("e") >= 0) s = String(+s);
    if (s.indexOf(".") >= 0) s = s.replace(/0+$/, "").replace(/\.$/, ".0");
    else s += ".0";
    return s + " mm";
  }
  function pct(p) { return p == null ? "–" : +(100 * p).toPrecision(3) + " %"; }
  function cycles(v) { return v == null ? "never within the RUL's reach" : UI.cyc(v) + " cycles"; }

  function kindOf(cond) {
    return ["crack_mean_m", "failure_probability", "rul_quantile", "engine_event"].filter(function (k) {
      return cond && cond[k] != null;
    })[0] || null;
  }

  /* a rule's condition in words: {"crack_mean_m": {"at_least": 0.03}} → "crack ≥ 30.0 mm" */
  function conditionWords(cond) {
    var k = kindOf(cond);
    if (k === "crack_mean_m") return "crack ≥ " + mm(cond.crack_mean_m.at_least);
    if (k === "failure_probability") {
      return "P(failure within " + UI.cyc(cond.failure_probability.horizon_cycles) + " cycles) ≥ " + pct(cond.failure_probability.at_least);
    }
    if (k === "rul_quantile") return "RUL " + pct(cond.rul_quantile.q) + " quantile ≤ " + UI.cyc(cond.rul_quantile.at_most) + " cycles";
    if (k === "engine_event") return EVENT_WORDS[cond.engine_event] || cond.engine_event;
    return JSON.stringify(cond);
  }

  /* the condition an event's values name (its rule may have changed or gone since) */
  function conditionOfValues(v) {
    if (!v) return null;
    if (v.crack_mean_m !== undefined) return { crack_mean_m: { at_least: v.at_least } };
    if (v.failure_probability !== undefined) return { failure_probability: { horizon_cycles: v.horizon_cycles, at_least: v.at_least } };
    if (v.rul_quantile !== undefined) return { rul_quantile: { q: v.q, at_most: v.at_most } };
    if (v.engine_event !== undefined) return { engine_event: v.engine_event };
    return null;
  }

  /* an event's deciding value in words: "30.6 mm", "24.1 %", "4,210 cycles", "yes" */
  function valueWords(v) {
    if (!v) return "–";
    if (v.rule_deleted) return "rule deleted";
    if (v.rule_disabled) return "rule disabled";
    if (v.crack_mean_m !== undefined) return mm(v.crack_mean_m);
    if (v.failure_probability !== undefined) return pct(v.failure_probability);
    if (v.rul_quantile !== undefined) return cycles(v.rul_quantile);
    if (v.engine_event !== undefined) return v.happened ? "it happened" : "it did not happen";
    return "–";
  }

  /* how far past its level an alert stands (1 at the level; more is worse), from its values */
  function severity(v) {
    if (!v) return 0;
    if (v.crack_mean_m !== undefined && v.at_least) return v.crack_mean_m / v.at_least;
    if (v.failure_probability !== undefined && v.at_least) return v.failure_probability / v.at_least;
    if (v.rul_quantile !== undefined) return v.rul_quantile == null ? 0 : v.at_most / Math.max(v.rul_quantile, 1e-9);
    return 1;
  }

  /* "3 min ago" ("in 2 min" for a time to come), with the ISO time (to the second, UTC) in its tooltip */
  function ago(iso) {
    var s = (Date.now() - Date.parse(iso)) / 1000;
    if (!isFinite(s)) return "–";
    var future = s < 0, w;
    s = Math.abs(s);
    if (s < 45) return "just now";
    if (s < 90) w = "1 min";
    else if (s < 3600) w = Math.round(s / 60) + " min";
    else if (s < 5400) w = "1 h";
    else if (s < 86400) w = Math.round(s / 3600) + " h";
    else if (s < 172800) w = "1 day";
    else w = Math.round(s / 86400) + " days";
    return future ? "in " + w : w + " ago";
  }
  function isoSeconds(iso) {
    var t = Date.parse(iso);
    return isFinite(t) ? new Date(t).toISOString().replace(/\.\d{3}Z$/, "Z") : String(iso);
  }
  function when(iso) {
    if (!iso) return "–";
    var full = isoSeconds(iso);
    return '<time datetime="' + esc(full) + '" title="' + esc(full) + '" data-ago="' + esc(iso) + '">' + esc(ago(iso)) + "</time>";
  }
  /* relative times age in place; nothing is announced (no live region holds them) */
  var ticking = false;
  function tick() {
    if (ticking) return;
    ticking = true;
    setInterval(function () {
      document.querySelectorAll("time[data-ago]").forEach(function (t) { t.textContent = ago(t.dataset.ago); });
    }, TICK_MS);
  }

  function assetLink(id, names) {
    var n = names[id];
    return '<a href="/ui/assets/' + encodeURIComponent(id) + '">' + (n != null ? esc(n) : '<span class="muted">' + esc(id.slice(0, 8)) + "…</span>") + "</a>";
  }

  function scopeWords(rule, names) {
    var where = rule.asset_id ? "asset " + assetLink(rule.asset_id, names) :
      rule.fleet ? 'fleet <a href="/ui/fleets/' + encodeURIComponent(rule.fleet) + '">' + esc(rule.fleet) + "</a>" : "every asset";
    return where + (rule.component ? ", component " + esc(rule.component) : "");
  }

  function namesOf(items) {
    var names = {};
    (items || []).forEach(function (it) { names[it.asset_id] = it.name; });
    return names;
  }

  /* ---------- current values: what each open alert's value is now ---------- */
  /* per asset: one GET /rul per distinct horizon (with every quantile its rules ask), and /state when a crack rule is open */
  function currentValues(assetId, alerts) {
    var horizons = {}, qs = {}, crack = false, base = "/v1/assets/" + encodeURIComponent(assetId);
    alerts.forEach(function (a) {
      var v = a.since.values || {};
      if (v.failure_probability !== undefined) horizons[v.horizon_cycles] = true;
      if (v.rul_quantile !== undefined) qs[v.q] = true;
      if (v.crack_mean_m !== undefined) crack = true;
    });
    var hs = Object.keys(horizons), quantiles = Object.keys(qs);
    var calls = [];
    if (hs.length || quantiles.length) {
      (hs.length ? hs : [null]).forEach(function (h) {
        var q = "?quantiles=" + encodeURIComponent((quantiles.length ? quantiles : ["0.5"]).join(","));
        calls.push(UI.api(base + "/rul" + q + (h ? "&horizon_cycles=" + encodeURIComponent(h) : "")).then(function (r) {
          return { kind: "rul", horizon: h, r: r };
        }));
      });
    }
    if (crack) calls.push(UI.api(base + "/state").then(function (r) { return { kind: "state", r: r }; }));
    return Promise.all(calls).then(function (answers) {
      var now = {};  /* component → {"p:<h>": p, "q:<q>": rul, crack: m} */
      answers.forEach(function (ans) {
        if (!ans.r.ok) return;
        (ans.r.data.components || []).forEach(function (c) {
          var slot = now[c.id] = now[c.id] || {};
          if (ans.kind === "state") { slot.crack = c.crack_m ? c.crack_m.mean : null; return; }
          if (ans.horizon) slot["p:" + (+ans.horizon)] = c.failure_probability ? c.failure_probability.p : null;
          Object.keys((c.rul_cycles || {}).quantiles || {}).forEach(function (q) { slot["q:" + (+q)] = c.rul_cycles.quantiles[q]; });
        });
      });
      return now;
    });
  }

  function currentWords(v, slot) {
    if (!slot) return "–";
    if (v.crack_mean_m !== undefined) return slot.crack === undefined ? "–" : mm(slot.crack);
    if (v.failure_probability !== undefined) { var p = slot["p:" + (+v.horizon_cycles)]; return p === undefined ? "–" : pct(p); }
    if (v.rul_quantile !== undefined) { var q = slot["q:" + (+v.q)]; return q === undefined ? "–" : cycles(q); }
    return "–";
  }

  /* ---------- open alerts, by asset, worst first, with paging ---------- */
  /* opts: asset (only its alerts: no grouping), assets (the summary's items: names and the order, first to
   * fail first; read when not given), page (kept across redraws) */
  var boxes = {};
  function openAlerts(box, opts) {
    if (!box) return Promise.resolve();
    opts = opts || {};
    var state = boxes[box.id] = boxes[box.id] || { page: 0 };
    var summary = opts.asset || opts.assets ? Promise.resolve({ ok: true, data: { items: opts.assets || [] } })
      : UI.getAll("/v1/assets/summary");
    return Promise.all([UI.api("/v1/alerts" + (opts.asset ? "?asset=" + encodeURIComponent(opts.asset) : "")),
                        UI.getAll("/v1/alert-rules"), summary]).then(function (res) {
      var open = res[0], rules = res[1], assets = res[2];
      if (!open.ok) { box.innerHTML = '<p class="error">' + esc(UI.problem(open)) + "</p>"; return; }
      if (!open.data.items.length) { box.innerHTML = '<p class="muted" id="no-alerts">No open alerts.</p>'; return; }
      var byRule = {};
      (rules.ok ? rules.data.items : []).forEach(function (r) { byRule[r.id] = r; });
      var items = assets.ok ? assets.data.items : [];
      var names = namesOf(items), rank = {};
      items.forEach(function (it, i) { rank[it.asset_id] = i; });
      if (opts.asset && opts.name) names[opts.asset] = opts.name;
      var groups = {};
      open.data.items.forEach(function (a) { (groups[a.asset] = groups[a.asset] || []).push(a); });
      var order = Object.keys(groups);
      order.forEach(function (id) {
        groups[id].sort(function (x, y) { return severity(y.since.values) - severity(x.since.values) || x.component.localeCompare(y.component); });
      });
      /* the first to fail first (the overview's order), then the most alerts, then by name */
      order.sort(function (x, y) {
        var rx = rank[x] === undefined ? Infinity : rank[x], ry = rank[y] === undefined ? Infinity : rank[y];
        if (rx !== ry) return rx < ry ? -1 : 1;
        return groups[y].length - groups[x].length || String(names[x] || x).localeCompare(String(names[y] || y));
      });
      var pages = Math.max(1, Math.ceil(order.length / GROUPS_PER_PAGE));
      state.page = Math.min(state.page, pages - 1);
      var shown = order.slice(state.page * GROUPS_PER_PAGE, (state.page + 1) * GROUPS_PER_PAGE);
      var total = open.data.items.length;
      box.innerHTML = (opts.asset ? "" : '<p class="status" data-slot="alerts-count">' + total + (total === 1 ? " open alert on " : " open alerts on ") +
        order.length + (order.length === 1 ? " asset" : " assets") + "</p>") +
        shown.map(function (id) { return groupHtml(id, groups[id], names, byRule, !opts.asset); }).join("") +
        (pages > 1 ? pagerHtml(box.id, state.page, pages) : "");
      if (pages > 1) {
        box.querySelectorAll("button[data-page]").forEach(function (b) {
          b.addEventListener("click", function () {
            state.page = +b.dataset.page;
            openAlerts(box, opts).then(function () {
              var first = box.querySelector(".alert-group h3 a, .alert-group h3");
              if (first) first.focus();
            });
          });
        });
      }
      tick();
      return Promise.all(shown.map(function (id) {
        return currentValues(id, groups[id]).then(function (now) {
          groups[id].forEach(function (a) {
            var cell = box.querySelector('tr[data-alert-event="' + a.since.id + '"] [data-slot="current"]');
            if (cell) cell.textContent = currentWords(a.since.values || {}, now[a.component]);
          });
        });
      }));
    });
  }

  function groupHtml(id, alerts, names, byRule, heading) {
    var rows = alerts.map(function (a) {
      var v = a.since.values || {}, rule = byRule[a.rule];
      var cond = rule ? rule.condition : conditionOfValues(v);
      return '<tr data-alert="' + esc(a.rule) + '" data-alert-event="' + esc(a.since.id) + '"><td data-label="component">' + esc(a.component) +
        '</td><td data-label="condition" data-slot="condition">' + esc(cond ? conditionWords(cond) : "–") +
        '</td><td class="num" data-label="when raised" data-slot="raised">' + esc(valueWords(v)) +
        ' <span class="sub muted">at ' + UI.cyc(a.since.cycles) + " cycles</span>" +
        '</td><td class="num" data-label="now" data-slot="current">…</td><td data-label="since" data-slot="since">' + when(a.since.time) +
        (a.since.acknowledged ? ' <span class="muted">(acknowledged by ' + esc(a.since.acknowledged.by) + ")</span>" : "") + "</td></tr>";
    }).join("");
    return '<section class="alert-group" data-asset-id="' + esc(id) + '">' +
      (heading ? '<h3 tabindex="-1">' + assetLink(id, names) + ' <span class="muted">· ' + alerts.length +
        (alerts.length === 1 ? " open alert" : " open alerts") + "</span></h3>" : "") +
      '<div class="scroll"><table class="data alerts-table"><thead><tr><th scope="col">component</th><th scope="col">condition</th>' +
      '<th scope="col" class="num">value when raised</th><th scope="col" class="num">value now</th><th scope="col">since</th></tr></thead>' +
      "<tbody>" + rows + "</tbody></table></div></section>";
  }

  function pagerHtml(id, page, pages) {
    var buttons = [];
    for (var i = 0; i < pages; i++) {
      buttons.push('<button type="button" data-page="' + i + '"' + (i === page ? ' aria-current="page" class="primary"' : "") + ">" + (i + 1) + "</button>");
    }
    return '<nav class="pager" aria-label="Pages of open alerts" data-slot="alerts-pager"><span class="status">page ' + (page + 1) + " of " + pages +
      "</span> " + buttons.join(" ") + "</nav>";
  }

  /* ---------- the alerts page ---------- */
  var page = { names: {}, assets: [], rules: [], feed: [], next: null, shown: FEED_SHOWN, polling: false };

  function alertsPage() {
    var form = document.getElementById("rule-form");
    wireForm(form);
    UI.getAll("/v1/assets/summary").then(function (r) {
      page.assets = r.ok ? r.data.items : [];
      page.names = namesOf(page.assets);
      fillAssets();
      return Promise.all([loadRules(), loadFeed(), loadWebhooks(),
                          openAlerts(document.getElementById("open-alerts"), { assets: page.assets })]);
    }).then(function () { poll(); });
  }

  function say(text) { document.getElementById("alerts-live").textContent = text; }

  function fillAssets() {
    var sel = document.getElementById("rule-asset");
    sel.innerHTML = page.assets.length ? page.assets.slice().sort(function (x, y) { return x.name.localeCompare(y.name, "en", { numeric: true }); })
      .map(function (a) { return '<option value="' + esc(a.asset_id) + '">' + esc(a.name) + "</option>"; }).join("")
      : '<option value="">no assets yet</option>';
  }

  function wireForm(form) {
    function show() {
      var scope = form.elements.scope.value, kind = form.elements.kind.value;
      form.querySelectorAll("[data-for]").forEach(function (f) {
        var k = f.dataset.for;
        f.hidden = !(k === scope || k === kind);
      });
    }
    form.elements.scope.addEventListener("change", show);
    form.elements.kind.addEventListener("change", show);
    show();
    form.addEventListener("submit", function (ev) {
      ev.preventDefault();
      var err = document.getElementById("rule-error"), status = document.getElementById("rule-status");
      var button = document.getElementById("rule-create");
      err.innerHTML = "";
      button.disabled = true;
      status.textContent = "creating…";
      UI.api("/v1/alert-rules", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(ruleBody(form)) })
        .then(function (r) {
          if (!r.ok) {
            status.textContent = "";
            err.innerHTML = '<p class="error" role="alert" data-slot="rule-error">The rule was refused: ' + esc(UI.problem(r)) + "</p>";
            return;
          }
          status.textContent = "created: " + conditionWords(r.data.condition);
          say("Rule created: " + conditionWords(r.data.condition) + ".");
          return loadRules();
        }).catch(function (e) {
          status.textContent = "";
          err.innerHTML = '<p class="error" role="alert" data-slot="rule-error">The rule could not be sent: ' + esc(e.message || e) + "</p>";
        }).finally(function () { button.disabled = false; });
    });
  }

  /* a number typed into the form: the number, or what was typed when it is none (the service says why it is refused) */
  function typed(input, scale) {
    var raw = input.value.trim();
    if (raw === "") return null;
    var v = Number(raw);
    return isFinite(v) ? v * (scale || 1) : raw;
  }

  /* the form as POST /v1/alert-rules takes it: mm → m and % → fractions; nothing checked here but what the form cannot send */
  function ruleBody(form) {
    var e = form.elements, kind = e.kind.value, cond = {};
    if (kind === "crack_mean_m") cond.crack_mean_m = { at_least: typed(e.crack_mm, 0.001) };
    else if (kind === "failure_probability") {
      cond.failure_probability = { horizon_cycles: typed(e.horizon_cycles), at_least: typed(e.probability_pct, 0.01) };
    } else if (kind === "rul_quantile") cond.rul_quantile = { q: typed(e.q_pct, 0.01), at_most: typed(e.at_most) };
    else cond.engine_event = e.engine_event.value;
    var out = { condition: cond };
    var h = typed(e.hysteresis_pct, 0.01);
    if (h !== null) out.hysteresis = h;
    if (e.scope.value === "asset") out.asset_id = e.asset_id.value || null;
    if (e.scope.value === "fleet") out.fleet = e.fleet.value.trim() || null;
    if (e.component.value.trim()) out.component = e.component.value.trim();
    return out;
  }

  function loadRules() {
    var box = document.getElementById("rules");
    return UI.getAll("/v1/alert-rules").then(function (r) {
      if (!r.ok) { box.innerHTML = '<p class="error">' + esc(UI.problem(r)) + "</p>"; return; }
      page.rules = r.data.items;
      if (!page.rules.length) {
        box.innerHTML = '<p class="muted" id="no-rules">No rules yet: create one above (or <code>POST /v1/alert-rules</code>).</p>';
        return;
      }
      box.innerHTML = '<table class="data" id="rules-table"><thead><tr><th scope="col">applies to</th><th scope="col">condition</th>' +
        '<th scope="col" class="num">hysteresis</th><th scope="col">state</th><th scope="col">created</th><th scope="col">actions</th></tr></thead><tbody>' +
        page.rules.map(function (rule) {
          var words = conditionWords(rule.condition);
          return '<tr data-rule-id="' + esc(rule.id) + '" data-enabled="' + rule.enabled + '"' + (rule.enabled ? "" : ' class="disabled"') + ">" +
            '<td data-label="applies to">' + scopeWords(rule, page.names) + '</td><td data-label="condition" data-slot="condition">' + esc(words) +
            '</td><td class="num" data-label="hysteresis">' + (kindOf(rule.condition) === "engine_event" ? "–" : pct(rule.hysteresis)) +
            '</td><td data-label="state" data-slot="state">' + (rule.enabled ? "enabled" : '<span class="badge">disabled</span>') +
            '</td><td data-label="created">' + when(rule.created_at) + '</td><td data-label="actions" class="actions">' +
            '<button type="button" data-action="toggle" aria-label="' + (rule.enabled ? "Disable" : "Enable") + " the rule " + esc(words) + '">' +
            (rule.enabled ? "Disable" : "Enable") + '</button> <button type="button" data-action="delete" aria-label="Delete the rule ' + esc(words) + '">Delete</button>' +
            "</td></tr>";
        }).join("") + '</tbody></table><div id="rule-action-error"></div>';
      box.querySelectorAll("tr[data-rule-id]").forEach(function (tr) {
        var rule = page.rules.filter(function (x) { return x.id === tr.dataset.ruleId; })[0];
        tr.querySelector('[data-action="toggle"]').addEventListener("click", function () { ruleAction(rule, "toggle"); });
        tr.querySelector('[data-action="delete"]').addEventListener("click", function () { ruleAction(rule, "delete"); });
      });
    });
  }

  function ruleAction(rule, action) {
    var words = conditionWords(rule.condition), path = "/v1/alert-rules/" + encodeURIComponent(rule.id);
    if (action === "delete" && !window.confirm("Delete the rule “" + words + "”? The alerts it holds open are cleared.")) return;
    var call = action === "delete" ? UI.api(path, { method: "DELETE" }) :
      UI.api(path, { method: "PATCH", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ enabled: !rule.enabled }) });
    call.then(function (r) {
      var err = document.getElementById("rule-action-error");
      if (!r.ok) {
        if (err) err.innerHTML = '<p class="error" role="alert" data-slot="rule-action-error">' + esc(UI.problem(r)) + "</p>";
        return;
      }
      say(action === "delete" ? "Rule deleted: " + words + "." : "Rule " + (rule.enabled ? "disabled" : "enabled") + ": " + words + ".");
      return Promise.all([loadRules(), openAlerts(document.getElementById("open-alerts"), { assets: page.assets })]).then(function () {
        var row = document.querySelector('tr[data-rule-id="' + rule.id + '"] [data-action="toggle"]');
        (row || document.getElementById("rules-heading")).focus();
      });
    });
  }

  /* ---------- the event feed: read to its end (the latest FEED_KEPT kept), then polled from its cursor ---------- */
  function loadFeed() {
    var box = document.getElementById("event-feed");
    function more(after) {
      return UI.api("/v1/events?limit=1000" + (after ? "&after=" + encodeURIComponent(after) : "")).then(function (r) {
        if (!r.ok) return r;
        page.feed = page.feed.concat(r.data.items).slice(-FEED_KEPT);
        page.next = r.data.next;
        return r.data.more ? more(r.data.next) : r;
      });
    }
    return more(null).then(function (r) {
      if (!r.ok) { box.innerHTML = '<p class="error">' + esc(UI.problem(r)) + "</p>"; return; }
      renderFeed();
    });
  }

  function feedRow(e) {
    var rule = page.rules.filter(function (x) { return x.id === e.rule; })[0];
    var cond = rule ? rule.condition : conditionOfValues(e.values);
    var kind = e.type === "raised" ? '<span class="badge raised">raised</span>' : '<span class="badge cleared">cleared</span>';
    return '<tr data-event-id="' + esc(e.id) + '" data-type="' + esc(e.type) + '"' + (e.superseded_at ? ' class="superseded"' : "") + ">" +
      '<td data-label="when">' + when(e.time) + '</td><td data-label="event">' + kind +
      (e.superseded_at ? ' <span class="muted">(derived again since: no longer stands)</span>' : "") +
      '</td><td data-label="asset">' + assetLink(e.asset, page.names) + " / " + esc(e.component) +
      '</td><td data-label="condition">' + esc(cond ? conditionWords(cond) : "–") +
      '</td><td class="num" data-label="value">' + esc(valueWords(e.values)) +
      '</td><td class="num" data-label="at cycles">' + (e.seq ? UI.cyc(e.cycles) : '<span class="muted">–</span>') +
      '</td><td data-label="acknowledged">' + (e.acknowledged ? "by " + esc(e.acknowledged.by) + " " + when(e.acknowledged.at) : "–") + "</td></tr>";
  }

  function renderFeed() {
    var box = document.getElementById("event-feed");
    if (!page.feed.length) { box.innerHTML = '<p class="muted" id="no-events">No events yet: a rule raises one when a reading meets its condition.</p>'; return; }
    var newest = page.feed.slice().reverse(), shown = newest.slice(0, page.shown);
    box.innerHTML = '<table class="data" id="events-table"><thead><tr><th scope="col">when</th><th scope="col">event</th>' +
      '<th scope="col">asset / component</th><th scope="col">condition</th><th scope="col" class="num">value</th>' +
      '<th scope="col" class="num">at cycles</th><th scope="col">acknowledged</th></tr></thead><tbody>' +
      shown.map(feedRow).join("") + "</tbody></table>" +
      (newest.length > shown.length ? '<p><button type="button" id="feed-more">Show ' + Math.min(FEED_SHOWN, newest.length - shown.length) +
        " older events</button> <span class=\"status\">" + shown.length + " of the latest " + newest.length + " shown</span></p>" : "");
    var more = document.getElementById("feed-more");
    if (more) more.addEventListener("click", function () { page.shown += FEED_SHOWN; renderFeed(); });
  }

  /* new events: added on top, the open alerts redrawn, and only the new ones announced */
  function poll() {
    if (page.polling) return;
    page.polling = true;
    function again() { setTimeout(step, POLL_MS); }
    function step() {
      if (document.hidden) { again(); return; }
      UI.api("/v1/events?limit=100" + (page.next ? "&after=" + encodeURIComponent(page.next) : "")).then(function (r) {
        if (!r.ok || !r.data.items.length) { again(); return; }
        var fresh = r.data.items;
        page.feed = page.feed.concat(fresh).slice(-FEED_KEPT);
        page.next = r.data.next;
        renderFeed();
        fresh.forEach(function (e) {
          var row = document.querySelector('tr[data-event-id="' + e.id + '"]');
          if (row) row.classList.add("updated");
        });
        var words = fresh.slice(-3).map(function (e) {
          var rule = page.rules.filter(function (x) { return x.id === e.rule; })[0];
          var cond = rule ? rule.condition : conditionOfValues(e.values);
          return (page.names[e.asset] || "an asset") + " " + e.component + ": " + (cond ? conditionWords(cond) : "alert") + " " + e.type;
        });
        say((fresh.length > 3 ? fresh.length + " new events, the latest: " : fresh.length === 1 ? "New event: " : fresh.length + " new events: ") +
            words.join("; ") + ".");
        openAlerts(document.getElementById("open-alerts"), { assets: page.assets }).then(again, again);
        loadWebhooks();
      }, again);
    }
    again();
  }

  /* ---------- webhooks and their deliveries (the latest DELIVERIES_SHOWN of each) ---------- */
  function loadWebhooks() {
    var box = document.getElementById("webhooks");
    return UI.getAll("/v1/webhooks").then(function (r) {
      if (!r.ok) { box.innerHTML = '<p class="error">' + esc(UI.problem(r)) + "</p>"; return; }
      if (!r.data.items.length) {
        box.innerHTML = '<p class="muted" id="no-webhooks">No webhooks: <code>POST /v1/webhooks</code> registers one (docs/alerts.md).</p>';
        return;
      }
      return Promise.all(r.data.items.map(latestDeliveries)).then(function (lists) {
        box.innerHTML = r.data.items.map(function (w, i) { return webhookHtml(w, lists[i]); }).join("");
      });
    });
  }

  function latestDeliveries(w) {
    var path = "/v1/webhooks/" + encodeURIComponent(w.id) + "/deliveries?limit=" + DELIVERIES_SHOWN;
    return UI.api(path + "&offset=0").then(function (r) {
      if (!r.ok || r.data.total <= DELIVERIES_SHOWN) return r;
      return UI.api(path + "&offset=" + (r.data.total - DELIVERIES_SHOWN));
    });
  }

  function webhookHtml(w, r) {
    var head = '<h3><code>' + esc(w.url) + '</code> <span class="muted">· ' + esc(w.events.join(", ")) + " · since " + when(w.created_at) + "</span></h3>";
    if (!r.ok) return '<section class="webhook" data-webhook-id="' + esc(w.id) + '">' + head + '<p class="error">' + esc(UI.problem(r)) + "</p></section>";
    var items = r.data.items.slice().reverse();
    var counts = {};
    items.forEach(function (d) { counts[d.status] = (counts[d.status] || 0) + 1; });
    var byId = {};
    page.feed.forEach(function (e) { byId[e.id] = e; });
    var rows = items.map(function (d) {
      var e = byId[d.event_id];
      var what = e ? esc(e.type) + " · " + assetLink(e.asset, page.names) + " / " + esc(e.component) : '<code>' + esc(d.event_id.slice(0, 8)) + "</code>";
      return '<tr data-delivery-id="' + d.id + '" data-status="' + esc(d.status) + '"><td data-label="event">' + what +
        '</td><td data-label="status"><span class="badge ' + esc(d.status) + '">' + esc(d.status) + "</span>" +
        '</td><td class="num" data-label="attempts">' + d.attempts + '</td><td class="num" data-label="answer">' + (d.last_status != null ? d.last_status : "–") +
        '</td><td data-label="error">' + (d.last_error ? esc(d.last_error) : "–") + '</td><td data-label="last attempt">' + when(d.last_attempt_at) +
        '</td><td data-label="next">' + (d.status === "pending" ? "next " + when(d.next_attempt_at) : d.delivered_at ? "delivered " + when(d.delivered_at) : "–") + "</td></tr>";
    }).join("");
    var summary = r.data.total + (r.data.total === 1 ? " delivery" : " deliveries") +
      (items.length < r.data.total ? ", the latest " + items.length + " listed" : "") +
      (items.length ? ": " + Object.keys(counts).sort().map(function (k) { return counts[k] + " " + k; }).join(", ") : "");
    return '<section class="webhook" data-webhook-id="' + esc(w.id) + '">' + head + '<p class="status" data-slot="delivery-counts">' + esc(summary) + "</p>" +
      (items.length ? '<div class="scroll"><table class="data deliveries"><thead><tr><th scope="col">event</th><th scope="col">status</th>' +
        '<th scope="col" class="num">attempts</th><th scope="col" class="num">last answer</th><th scope="col">last error</th>' +
        '<th scope="col">last attempt</th><th scope="col">next / delivered</th></tr></thead><tbody>' + rows + "</tbody></table></div>" : "") + "</section>";
  }

  window.ResonanceAlerts = { open: openAlerts, conditionWords: conditionWords, mm: mm };
  UI.pages.alerts = alertsPage;
})();
