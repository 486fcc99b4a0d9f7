/* Resonance dashboard: key prompt, API calls, fleet, system and asset pages (fleet fits: fleets.js).
 * Plain browser JavaScript, no library, no build step. */
(function () {
  "use strict";
  var C = window.Charts, esc = C.esc, fmt = C.fmt;
  var KEY = "resonance.apiKey";
  var body = document.body;
  var needsKey = body.dataset.auth === "keys";

  /* ---------- the API key (kept for the browser session only) ---------- */
  function getKey() { try { return sessionStorage.getItem(KEY); } catch (e) { return null; } }
  function setKey(k) { try { sessionStorage.setItem(KEY, k); } catch (e) { /* private mode */ } }
  function forgetKey() { try { sessionStorage.removeItem(KEY); } catch (e) { /* ignore */ } }

  function showAuth() {
    var el = document.getElementById("auth-status");
    if (!el) return;
    if (!needsKey) { el.textContent = "open mode (no API keys configured)"; return; }
    if (getKey()) {
      el.innerHTML = 'API key set for this browser session <button type="button" id="forget-key">Forget key</button>';
      document.getElementById("forget-key").onclick = function () { forgetKey(); location.reload(); };
    } else {
      el.textContent = "no API key";
    }
  }

  var prompting = null;
  function askKey(message) {
    if (prompting) return prompting;
    prompting = new Promise(function (resolve) {
      var dlg = document.createElement("dialog");
      dlg.className = "key";
      dlg.innerHTML = '<form method="dialog"><h2>API key</h2><p>This service needs an API key (one of ' +
        "<code>PHM_API_KEYS</code>). It is kept in this browser tab's session storage only.</p>" +
        (message ? '<p class="error" role="alert">' + esc(message) + "</p>" : "") +
        '<p><label for="api-key-input">Key</label> <input type="password" id="api-key-input" autocomplete="off" required></p>' +
        '<p><button type="submit" class="primary" id="api-key-submit">Use this key</button></p></form>';
      document.body.appendChild(dlg);
      dlg.querySelector("form").addEventListener("submit", function (ev) {
        ev.preventDefault();
        var v = dlg.querySelector("input").value.trim();
        if (!v) return;
        setKey(v);
        dlg.close();
        dlg.remove();
        prompting = null;
        showAuth();
        resolve(v);
      });
      dlg.addEventListener("cancel", function (ev) { ev.preventDefault(); });
      dlg.showModal();
      dlg.querySelector("input").focus();
    });
    return prompting;
  }

  function headers(extra) {
    var h = extra || {};
    var k = getKey();
    if (needsKey && k) h["X-API-Key"] = k;
    return h;
  }

  /* fetch with the key; a 401 asks for the key again and retries */
  function api(path, opts) {
    opts = opts || {};
    var ready = needsKey && !getKey() ? askKey() : Promise.resolve();
    return ready.then(function () {
      return fetch(path, { method: opts.method || "GET", headers: headers(opts.headers), body: opts.body });
    }).then(function (res) {
      if (res.status === 401 && needsKey) {
        forgetKey();
        return askKey("That key was refused (401). Enter a valid key.").then(function () { return api(path, opts); });
      }
      var type = res.headers.get("content-type") || "";
      var parse = type.indexOf("json") >= 0 ? res.json() : res.text();
      return parse.then(function (data) { return { status: res.status, ok: res.ok, data: data }; });
    });
  }

  function getAll(path, key) {
    var items = [];
    function page(offset) {
      var sep = path.indexOf("?") >= 0 ? "&" : "?";
      return api(path + sep + "limit=1000&offset=" + offset).then(function (r) {
        if (!r.ok) return r;
        items = items.concat(r.data[key || "items"]);
        if (items.length < r.data.total && r.data[key || "items"].length) return page(items.length);
        return { status: 200, ok: true, data: { items: items, total: r.data.total } };
      });
    }
    return page(0);
  }

  function notFound(what) {
    document.title = "Not found · Resonance";
    document.getElementById("main").innerHTML = '<h1 data-not-found="1">Not found</h1><p class="lead">' + esc(what) +
      ' does not exist, or belongs to another tenant.</p><p><a href="/ui/">Back to the fleet</a></p>';
  }

  function problem(r) {
    var d = r.data || {};
    return (d.title || "Error") + " (" + r.status + ")" + (d.detail ? ": " + d.detail : "");
  }

  function cycles(v) { return cyc(v) + (Math.round(v) === 1 ? " cycle" : " cycles"); }
  function mm(m) { return m == null ? "–" : (m * 1000).toFixed(3) + " mm"; }
  function cyc(v) { return v == null ? "–" : Math.round(v).toLocaleString("en-GB"); }
  function pct(p) { return p == null ? "–" : (100 * p).toFixed(p < 0.001 && p > 0 ? 3 : 1) + " %"; }

  /* ---------- sortable tables ---------- */
  function sortable(table) {
    table.querySelectorAll("th button.sort").forEach(function (btn) {
      btn.addEventListener("click", function () {
        var th = btn.parentElement, col = +btn.dataset.key;
        var dir = th.getAttribute("aria-sort") === "descending" ? "ascending" : "descending";
        table.querySelectorAll("th").forEach(function (h) { h.removeAttribute("aria-sort"); });
        th.setAttribute("aria-sort", dir);
        var tbody = table.tBodies[0];
        var rows = Array.prototype.slice.call(tbody.rows);
        rows.sort(function (a, b) {
          var x = a.cells[col].dataset.value, y = b.cells[col].dataset.value;
          var nx = parseFloat(x), ny = parseFloat(y);
          var c = isNaN(nx) || isNaN(ny) ? String(x).localeCompare(String(y), "en", { numeric: true }) : nx - ny;
          return dir === "ascending" ? c : -c;
        });
        rows.forEach(function (r) { tbody.appendChild(r); });
      });
    });
  }

  /* ---------- fleet page (the overview: GET /v1/assets/summary, docs/ui.md) ---------- */
  /* rows shown at first (more on asking), and the share of rows at 0 or 100 % past which a horizon says nothing */
  var ROWS_SHOWN = 100, SATURATED = 0.8;
  /* the label of a run-to-failure test record: hidden from the overview unless asked (docs/ui.md) */
  var TEST_RECORD = "test-record";
  var fleet = { items: [], meta: null, horizon: null, sort: { key: "q05", dir: "ascending" }, shown: ROWS_SHOWN,
                names: {}, run: 0 };
  /* each column: how a row sorts by it (null last whichever the direction) and its first direction */
  var FLEET_COLUMNS = {
    name: { first: "ascending", value: function (it) { return it.name.toLowerCase(); } },
    driving: { first: "ascending", value: function (it) { return it.driving_component.toLowerCase(); } },
    crack: { first: "descending", value: function (it) { return it.crack_ratio; } },
    q05: { first: "ascending", value: function (it) { return it.inspected ? it.rul_q05_cycles : null; } },
    median: { first: "ascending", value: function (it) { return it.inspected ? it.rul_median_cycles : null; } },
    risk: { first: "descending", value: function (it) { return it.failure_probability; } }
  };

  function fleetPage() {
    var form = document.getElementById("horizon-form"), input = document.getElementById("horizon");
    var params = new URLSearchParams(location.search);
    var filters = document.getElementById("fleet-filters");
    ["q", "fleet", "system", "state", "records"].forEach(function (k) { if (params.get(k)) filters.elements[k].value = params.get(k); });
    if (params.get("sort") && FLEET_COLUMNS[params.get("sort")]) {
      fleet.sort = { key: params.get("sort"), dir: params.get("dir") === "descending" ? "descending" : "ascending" };
    }
    var h = parseFloat(params.get("horizon"));
    fleet.horizon = h > 0 ? h : null;
    form.addEventListener("submit", function (ev) {
      ev.preventDefault();
      var v = parseFloat(input.value);
      if (!(v > 0)) { input.setCustomValidity("a positive number of cycles"); input.reportValidity(); return; }
      input.setCustomValidity("");
      fleet.horizon = v;
      keepAddress();
      loadAssets();
    });
    filters.addEventListener("submit", function (ev) { ev.preventDefault(); });
    /* the test records are a filter of the service's (they take no part in the ranking or the default
     * horizon while hidden): changing it reads the summary again */
    var refilter = function () { fleet.shown = ROWS_SHOWN; keepAddress(); renderRows(); };
    var records = function (ev) { return ev.target && ev.target.name === "records"; };
    filters.addEventListener("input", function (ev) { if (!records(ev)) refilter(); });
    filters.addEventListener("change", function (ev) {
      if (!records(ev)) { refilter(); return; }
      fleet.shown = ROWS_SHOWN; keepAddress(); loadAssets();
    });
    loadSystems().then(function () { if (fleet.meta) { fillFilters(); renderRows(); } });
    loadAssets().then(function () { listenFleet(); loadAlerts("alerts", null); });
  }

  /* the horizon, filters and order in the address, so a reload or a shared link shows the same table */
  function keepAddress() {
    var f = document.getElementById("fleet-filters").elements, q = new URLSearchParams();
    if (fleet.horizon) q.set("horizon", fleet.horizon);
    ["q", "fleet", "system", "state", "records"].forEach(function (k) { if (f[k].value) q.set(k, f[k].value); });
    if (fleet.sort.key !== "q05" || fleet.sort.dir !== "ascending") { q.set("sort", fleet.sort.key); q.set("dir", fleet.sort.dir); }
    var s = q.toString();
    history.replaceState(null, "", location.pathname + (s ? "?" + s : ""));
  }

  /* the whole summary, in as few requests as its size allows (one up to 1,000 assets) */
  function readSummary() {
    var items = [], meta = null;
    var records = document.getElementById("fleet-filters").elements.records.value;
    var base = "/v1/assets/summary?limit=1000" + (fleet.horizon ? "&horizon_cycles=" + encodeURIComponent(fleet.horizon) : "") +
      (records === "shown" ? "" : (records === "only" ? "&label=" : "&exclude_label=") + TEST_RECORD);
    function page(offset) {
      return api(base + "&offset=" + offset).then(function (r) {
        if (!r.ok) return r;
        meta = meta || r.data;
        items = items.concat(r.data.items);
        if (items.length < r.data.total && r.data.items.length) return page(items.length);
        return { ok: true, status: 200, data: { items: items, total: r.data.total, meta: meta } };
      });
    }
    return page(0);
  }

  function loadAssets() {
    var box = document.getElementById("assets"), status = document.getElementById("fleet-status");
    var run = ++fleet.run, t0 = performance.now();
    status.textContent = "ranking the assets…";
    return readSummary().then(function (r) {
      if (run !== fleet.run) return;
      if (!r.ok) { box.innerHTML = '<p class="error">' + esc(problem(r)) + "</p>"; status.textContent = ""; return; }
      fleet.items = r.data.items;
      fleet.meta = r.data.meta;
      fleet.rank = {};
      fleet.items.forEach(function (it, i) { fleet.rank[it.asset_id] = i + 1; });
      document.getElementById("horizon").value = fleet.meta.horizon_cycles;
      if (!fleet.items.length && fleet.meta.excluded) {  /* every asset left out by the test-record filter */
        var only = document.getElementById("fleet-filters").elements.records.value === "only", n = fleet.meta.excluded;
        assetsEmpty = false;
        box.innerHTML = '<div class="empty" id="no-kept"><p>' + (only ? "No asset is a test record; " + n + " in service " +
          (n === 1 ? "is" : "are") + " hidden." : (n === 1 ? "The only asset is a" : "All " + n + " assets are") +
          " run-to-failure test record" + (n === 1 ? "" : "s") + ", hidden by the <b>Test records</b> filter.") +
          ' <button type="button" id="show-records">Show every asset</button></p></div>';
        document.getElementById("show-records").onclick = function () {
          document.getElementById("fleet-filters").elements.records.value = "shown"; keepAddress(); loadAssets();
        };
        status.textContent = "";
        return;
      }
      if (!fleet.items.length) {
        assetsEmpty = true;
        box.innerHTML = '<div class="empty" id="no-assets"><p><strong>No assets yet</strong> — <code>POST /v1/assets</code> ' +
          'with its components (see <a href="/docs">the API docs</a> and the README walk-through), then post measurements ' +
          'to <code>/v1/assets/{id}/measurements</code>.</p><div id="demo-offer"></div></div>';
        status.textContent = "";
        renderDemoOffer();
        return;
      }
      assetsEmpty = false;
      fillFilters();
      if (!document.getElementById("fleet-table")) box.innerHTML = fleetTable();
      wireSort();
      renderHorizon();
      renderRows();
      status.textContent = fleet.items.length + (fleet.items.length === 1 ? " asset, " : " assets, ") + Math.round(performance.now() - t0) + " ms";
    });
  }

  function fleetTable() {
    var th = function (key, label, cls) {
      return '<th scope="col"' + (cls ? ' class="' + cls + '"' : "") + ' data-sort-key="' + key + '"><button type="button" class="sort">' + label + "</button></th>";
    };
    return '<table class="data" id="fleet-table"><caption class="sr-only" id="fleet-caption"></caption><thead><tr>' +
      '<th scope="col" class="num">#</th>' + th("name", "asset") + th("driving", "driving component") +
      th("crack", "crack ÷ critical") + th("q05", "RUL 5 % (cycles)", "num") + th("median", "RUL median (cycles)", "num") +
      th("risk", 'P(failure within <span data-slot="horizon-head"></span>)') + "</tr></thead><tbody></tbody></table>" +
      '<p id="more-rows"></p>';
  }

  function wireSort() {
    document.querySelectorAll("#fleet-table th[data-sort-key] button.sort").forEach(function (btn) {
      if (btn.dataset.wired) return;
      btn.dataset.wired = "1";
      btn.addEventListener("click", function () {
        var key = btn.parentElement.dataset.sortKey;
        var dir = fleet.sort.key === key ? (fleet.sort.dir === "ascending" ? "descending" : "ascending") : FLEET_COLUMNS[key].first;
        fleet.sort = { key: key, dir: dir };
        keepAddress();
        renderRows();
      });
    });
  }

  /* the fleets and systems the rows belong to, as the filters' choices (what was picked is kept) */
  function fillFilters() {
    var fleets = {}, systems = {};
    fleet.items.forEach(function (it) {
      if (it.fleet) fleets[it.fleet] = 1;
      it.components.forEach(function (c) { if (c.fleet) fleets[c.fleet] = 1; });
      if (it.system_id) systems[it.system_id] = 1;
    });
    systemsSeen.forEach(function (s) { fleet.names[s.id] = s.name; });
    function fill(id, values, label) {
      var sel = document.getElementById(id), keep = sel.value || new URLSearchParams(location.search).get(sel.name) || "";
      sel.innerHTML = '<option value="">all</option>' + values.map(function (v) {
        return '<option value="' + esc(v) + '">' + esc(label(v)) + "</option>";
      }).join("");
      sel.value = values.indexOf(keep) >= 0 ? keep : "";
    }
    fill("filter-fleet", Object.keys(fleets).sort(), function (v) { return v; });
    fill("filter-system", Object.keys(systems).sort(function (a, b) {
      return String(fleet.names[a] || a).localeCompare(String(fleet.names[b] || b));
    }), function (v) { return fleet.names[v] || v.slice(0, 8); });
  }

  function fleetFilter() {
    var f = document.getElementById("fleet-filters").elements;
    var q = f.q.value.trim().toLowerCase(), fl = f.fleet.value, sys = f.system.value, state = f.state.value;
    return function (it) {
      if (q && it.name.toLowerCase().indexOf(q) < 0) return false;
      if (fl && it.fleet !== fl && !it.components.some(function (c) { return c.fleet === fl; })) return false;
      if (sys && it.system_id !== sys) return false;
      if (state === "never" && it.inspected) return false;
      if (state === "inspected" && !it.inspected) return false;
      return true;
    };
  }

  function sortedRows(rows) {
    var col = FLEET_COLUMNS[fleet.sort.key], sign = fleet.sort.dir === "ascending" ? 1 : -1;
    if (fleet.sort.key === "q05" && fleet.sort.dir === "ascending") return rows;  /* the summary's own order */
    return rows.slice().sort(function (a, b) {
      var x = col.value(a), y = col.value(b);
      if (x == null || y == null) return x == null && y == null ? fleet.rank[a.asset_id] - fleet.rank[b.asset_id] : x == null ? 1 : -1;
      var c = typeof x === "string" ? x.localeCompare(y, "en", { numeric: true }) : x - y;
      return c ? sign * c : fleet.rank[a.asset_id] - fleet.rank[b.asset_id];
    });
  }

  /* a small bar (an SVG: the policy allows no style attribute), its meaning told by the text beside it */
  function bar(fraction, cls) {
    var w = Math.max(0, Math.min(1, fraction || 0)) * 100;
    return '<svg class="bar ' + cls + '" viewBox="0 0 100 10" preserveAspectRatio="none" aria-hidden="true" focusable="false">' +
      '<rect class="track" width="100" height="10"/><rect class="fill" width="' + w.toFixed(1) + '" height="10"/></svg>';
  }

  function riskClass(p) { return p >= 0.5 ? "risk-bad" : p >= 0.05 ? "risk-warn" : "risk-ok"; }

  function fleetRow(it) {
    var drive = it.components.filter(function (c) { return c.id === it.driving_component; })[0] || {};
    var where = [it.fleet ? "fleet " + esc(it.fleet) : "", it.system_id ? "system " + esc(fleet.names[it.system_id] || it.system_id.slice(0, 8)) : ""]
      .filter(Boolean).join(" · ");
    var ratio = it.crack_ratio, p = it.failure_probability;
    var crack = ratio == null ? "–" : bar(ratio, ratio >= 0.8 ? "crack-high" : "crack") + ' <span class="figure">' + Math.round(ratio * 100) + " %</span>" +
      '<span class="sub muted">' + (drive.crack_m * 1000).toFixed(2) + " of " + (drive.critical_crack_m * 1000).toFixed(2) + " mm</span>";
    var q95 = it.rul_q95_cycles == null ? "never fails" : cyc(it.rul_q95_cycles);
    var prior = it.inspected ? "" : '<span class="sub muted">from the prior</span>';
    var record = (it.labels || []).indexOf(TEST_RECORD) >= 0;
    return '<tr data-asset-id="' + esc(it.asset_id) + '" data-risk="' + p + '" data-version="' + it.version + '"' + (it.inspected ? "" : ' data-state="never"') +
      (record ? ' data-test-record=""' : "") + ">" +
      '<td class="num rank">' + fleet.rank[it.asset_id] + "</td>" +
      '<td class="asset"><a href="/ui/assets/' + encodeURIComponent(it.asset_id) + '">' + esc(it.name) + "</a>" +
      (it.inspected ? "" : ' <span class="badge" data-slot="never-inspected">never inspected</span>') +
      (record ? ' <span class="badge record" data-slot="test-record" title="a run-to-failure test record, not in service">test record</span>' : "") +
      (where ? '<span class="sub muted">' + where + "</span>" : "") + "</td>" +
      '<td data-slot="driving" data-label="driving component">' + esc(it.driving_component) +
      (drive.unit_id ? ' <span class="muted">(unit ' + esc(drive.unit_id) + ")</span>" : "") +
      (it.components.length > 1 ? '<span class="sub muted">first of ' + it.components.length + " to fail</span>" : "") + "</td>" +
      '<td class="crack-cell" data-slot="crack" data-label="crack ÷ critical">' + crack + "</td>" +
      '<td class="num" data-slot="q05" data-label="RUL 5 % (cycles)">' + (it.rul_q05_cycles == null ? "never fails" : cyc(it.rul_q05_cycles)) + prior + "</td>" +
      '<td class="num" data-slot="median" data-label="RUL median (cycles)">' + (it.rul_median_cycles == null ? "never fails" : cyc(it.rul_median_cycles)) +
      '<span class="sub muted">95 %: ' + q95 + "</span></td>" +
      '<td class="risk-cell ' + riskClass(p) + '" data-slot="risk" data-label="P(failure within ' + cyc(fleet.meta.horizon_cycles) + ' cycles)">' +
      bar(p, "risk") + ' <span class="figure">' + pct(p) + "</span></td></tr>";
  }

  function renderRows(changed) {
    var table = document.getElementById("fleet-table");
    if (!table || !fleet.meta) return;
    var shown = fleet.items.filter(fleetFilter()), rows = sortedRows(shown), cut = rows.slice(0, fleet.shown);
    table.tBodies[0].innerHTML = cut.map(fleetRow).join("") ||
      '<tr><td colspan="7" class="muted" id="no-match">No asset matches the filters.</td></tr>';
    (changed || []).forEach(function (id) {
      var tr = table.querySelector('tr[data-asset-id="' + CSS.escape(id) + '"]');
      if (tr) tr.classList.add("updated");
    });
    table.querySelectorAll("th[data-sort-key]").forEach(function (th) {
      if (th.dataset.sortKey === fleet.sort.key) th.setAttribute("aria-sort", fleet.sort.dir); else th.removeAttribute("aria-sort");
    });
    var label = { name: "name", driving: "driving component", crack: "crack ÷ critical", q05: "RUL 5 % quantile", median: "RUL median",
                  risk: "failure probability" }[fleet.sort.key];
    document.getElementById("fleet-caption").textContent = "Assets by " + label + ", " + fleet.sort.dir +
      "; failure probability within " + cyc(fleet.meta.horizon_cycles) + " cycles";
    var records = document.getElementById("fleet-filters").elements.records.value, excluded = fleet.meta.excluded || 0;
    document.getElementById("filter-count").textContent = (shown.length === fleet.items.length ?
      fleet.items.length + (fleet.items.length === 1 ? " asset" : " assets") :
      shown.length + " of " + fleet.items.length + " assets") + (excluded && !records ? ", " + excluded + " test record" +
      (excluded === 1 ? "" : "s") + " hidden" : excluded && records === "only" ? ", " + excluded + " in service hidden" : "");
    var more = document.getElementById("more-rows");
    more.innerHTML = rows.length > cut.length ? '<button type="button" id="show-all">Show all ' + rows.length + " assets</button> " +
      '<span class="muted">the first ' + cut.length + " are shown</span>" : "";
    var all = document.getElementById("show-all");
    if (all) all.onclick = function () { fleet.shown = Infinity; renderRows(); };
  }

  /* the horizon: the service's default (the median RUL) or the one asked; flagged when it ranks next to nothing */
  function renderHorizon() {
    var m = fleet.meta, hint = document.getElementById("horizon-hint");
    document.querySelector('[data-slot="horizon-head"]').textContent = cycles(m.horizon_cycles);
    document.getElementById("horizon-note").textContent = m.horizon_default ? "the fleet's median RUL" : "";
    if (!(m.saturated_fraction > SATURATED)) { hint.innerHTML = ""; return; }
    var n = Math.round(m.saturated_fraction * fleet.items.length), median = m.median_rul_cycles;
    hint.innerHTML = '<p class="warn" data-slot="horizon-saturated" role="note">Within ' + cycles(m.horizon_cycles) + " " + n + " of " +
      fleet.items.length + " assets read 0 % or 100 %: this horizon ranks next to nothing. " +
      (m.horizon_default ? "Even the fleet's median RUL saturates: the RUL columns rank the assets." :
        median != null ? '<button type="button" id="use-median">Use the fleet\'s median RUL (' + cyc(median) + " cycles)</button>" :
        "Try a horizon nearer the assets' RUL.") + "</p>";
    var use = document.getElementById("use-median");
    if (use) use.onclick = function () { fleet.horizon = null; keepAddress(); loadAssets(); };
  }

  /* live: the overview's events stream names the assets written; the summary is read again (one request)
   * and only what changed is announced, for the rows the reader's filters show */
  function listenFleet() {
    if (!fleet.meta) return;
    var es = eventStream("/ui/events", {
      assets: function (data) {
        var d = JSON.parse(data);
        if (d.changed === undefined) return;  /* the first event: the count at the start */
        var before = {};
        fleet.items.forEach(function (it) { before[it.asset_id] = it; });
        var wasEmpty = !fleet.items.length;
        loadAssets().then(function () {
          loadAlerts("alerts", null);  /* a reading may raise or clear one, and moves the values now */
          if (wasEmpty || !fleet.meta) return;
          renderRows(d.changed);
          announceFleet(before, d);
        });
      },
      missing: function () { es.close(); }
    });
    window.addEventListener("beforeunload", function () { es.close(); });
  }

  function announceFleet(before, d) {
    var visible = fleetFilter(), said = [];
    d.changed.forEach(function (id) {
      var now = fleet.items.filter(function (it) { return it.asset_id === id; })[0], was = before[id];
      if (!now || !visible(now)) return;
      if (!was) { said.push(now.name + " added"); return; }
      var parts = [];
      if (was.rul_q05_cycles !== now.rul_q05_cycles) parts.push("RUL 5 % " + cyc(was.rul_q05_cycles) + " → " + cyc(now.rul_q05_cycles) + " cycles");
      if (was.crack_ratio !== now.crack_ratio && now.crack_ratio != null) parts.push("crack " + Math.round(now.crack_ratio * 100) + " % of critical");
      if (fleet.rank[id] !== undefined) parts.push("rank " + fleet.rank[id]);
      said.push(now.name + ": " + (parts.join(", ") || "updated"));
    });
    d.removed.forEach(function (id) { if (before[id] && visible(before[id])) said.push(before[id].name + " deleted"); });
    if (said.length) {
      document.getElementById("fleet-live").textContent = said.length > 3 ? said.length + " assets changed: " + said.slice(0, 3).join("; ") + "; …" :
        said.join("; ") + ".";
    }
  }

  /* ---------- open alerts (fleet and asset pages; docs/alerts.md): drawn by alerts.js ---------- */
  /* on the overview the summary it already read names the assets and orders them; on an asset page, its name */
  function loadAlerts(boxId, assetId, assetName) {
    var A = window.ResonanceAlerts;
    if (!A) return Promise.resolve();
    return A.open(document.getElementById(boxId), assetId ? { asset: assetId, name: assetName } : { assets: fleet.items });
  }

  var systemsSeen = [];
  function loadSystems() {
    var box = document.getElementById("systems");
    return getAll("/v1/systems").then(function (r) {
      if (!r.ok) { box.innerHTML = '<p class="error">' + esc(problem(r)) + "</p>"; return; }
      systemsSeen = r.data.items;
      if (!r.data.items.length) {
        box.innerHTML = '<div class="empty">No systems yet — <code>POST /v1/systems</code> a FRAM definition ' +
          '(for example <code>examples/steam_turbine.json</code>); see <a href="/docs">the API docs</a>.</div>';
        return;
      }
      box.innerHTML = '<table class="data" id="systems-table"><thead><tr><th>system</th><th class="num">units</th>' +
        '<th class="num">couplings</th><th>description</th></tr></thead><tbody>' +
        r.data.items.map(function (s) {
          return '<tr><td><a href="/ui/systems/' + encodeURIComponent(s.id) + '">' + esc(s.name) + '</a></td><td class="num">' +
            s.units + '</td><td class="num">' + s.couplings + "</td><td>" + esc(s.description || "") + "</td></tr>";
        }).join("") + "</tbody></table>";
      renderDemoOffer();
    });
  }

  var assetsEmpty = false;
  function renderDemoOffer() {
    var slot = document.getElementById("demo-offer");
    if (!slot || !assetsEmpty) return;
    var st = systemsSeen.filter(function (s) { return s.units >= 4; })[0];
    if (!st) return;
    slot.innerHTML = '<p><button type="button" id="demo-asset">Create a demo asset</button> ' +
      '<span class="muted">a compact-tension rotor specimen bound to unit f4 of “' + esc(st.name) +
      '”, with four inspections (the README walk-through).</span></p>';
    document.getElementById("demo-asset").onclick = function () { createDemo(st.id); };
  }

  function createDemo(systemId) {
    var body = {
      name: "unit-3 HP rotor (demo)", system_id: systemId, particle_budget: 4000, seed: 11,
      components: [{ id: "rotor", unit_id: "f4", estimator: { method: "coupling_aware" }, model: {
        geometry: { type: "ct", width_m: 0.05, thickness_m: 0.0125 }, load: { delta_p_n: 12000 },
        stress_ratio: 0.1, critical_crack_m: 0.035, measurement_noise_m: 0.0002,
        prior: { crack_m: { mean: 0.0125, sd: 0.0002 }, log10_c: { mean: -11.3, sd: 0.2 }, m: { mean: 3.0, sd: 0.1 } } } }]
    };
    api("/v1/assets", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })
      .then(function (r) {
        if (!r.ok) { alert(problem(r)); return; }
        var id = r.data.id;
        var ms = [[5000, 0.01279], [10000, 0.01304], [15000, 0.01337], [20000, 0.01366]].map(function (p) {
          return { component: "rotor", cycles: p[0], value: p[1] };
        });
        return api("/v1/assets/" + id + "/measurements", { method: "POST", headers: { "Content-Type": "application/json" },
          body: JSON.stringify({ measurements: ms }) }).then(function () { location.href = "/ui/assets/" + id; });
      });
  }

  /* ---------- system page ---------- */
  function systemPage() {
    var content = document.getElementById("content");
    var frag = content && content.dataset.fragment;
    var ready = frag ? api(frag).then(function (r) {
      if (r.status === 404) { notFound("This system"); return false; }
      if (!r.ok) { content.innerHTML = '<p class="error">' + esc(problem(r)) + "</p>"; return false; }
      content.innerHTML = r.data;
      return true;
    }) : Promise.resolve(true);
    ready.then(function (ok) { if (ok) initSystem(); });
  }

  function initSystem() {
    var sys = document.getElementById("system");
    if (!sys) return;
    var older = sys.dataset.revision !== sys.dataset.currentRevision;  /* an earlier revision (?revision=) */
    document.title = sys.querySelector("h1").textContent + (older ? ", revision " + sys.dataset.revision : "") + " · Resonance";
    var data = JSON.parse(document.getElementById("unit-data").textContent);
    sortable(document.getElementById("indices"));
    var svg = sys.querySelector("svg.fram");  /* none past the drawing size: a summary and the table */
    /* zoom and pan (system.js): on a narrow screen the drawing keeps a readable scale and scrolls in its frame */
    var drawing = window.ResonanceSystem;
    function select(uid) {
      if (svg) {
        svg.querySelectorAll("g.unit").forEach(function (g) { g.classList.toggle("selected", g.dataset.unitId === uid); });
        svg.querySelectorAll("path.coupling").forEach(function (p) {
          var ends = p.dataset.coupling.split("->");
          var touches = ends[0] === uid || ends[1] === uid;
          p.classList.toggle("hi", touches);
          p.classList.toggle("dim", !touches);
        });
      }
      document.querySelectorAll("tr[data-unit-row]").forEach(function (tr) { tr.classList.toggle("selected", tr.dataset.unitRow === uid); });
      showUnit(data.units[uid], data.states);
      if (drawing) drawing.details(uid);
      var u = data.units[uid], live = document.getElementById("system-live");
      if (u && live) live.textContent = u.id + " · " + u.name + ": its details are shown after the drawing.";
    }
    if (svg) {
      svg.querySelectorAll("g.unit").forEach(function (g) {
        g.addEventListener("click", function () {
          select(g.dataset.unitId);
          document.getElementById("unit-details").scrollIntoView({ block: "nearest" });
        });
        g.addEventListener("keydown", function (ev) { if (ev.key === "Enter" || ev.key === " ") { ev.preventDefault(); select(g.dataset.unitId); } });
      });
    }
    document.querySelectorAll("tr[data-unit-row]").forEach(function (tr) {
      tr.addEventListener("click", function () { select(tr.dataset.unitRow); });
      tr.addEventListener("keydown", function (ev) { if (ev.key === "Enter") select(tr.dataset.unitRow); });
    });
    if (drawing && svg) drawing.init(svg, select);
  }

  /* the units a unit is fed by or feeds: the first ones named, the others counted */
  function names(list, more) {
    if (!list) return '<span class="muted">not listed (see the GraphML)</span>';
    return (list.map(esc).join(", ") || "—") + (more ? " and " + more + " more" : "");
  }

  var ASPECT_NAMES = { T: "time", C: "control", I: "input", O: "output", P: "precondition", R: "resource" };
  function showUnit(u, states) {
    var box = document.getElementById("unit-details");
    if (!u) return;
    var asp = ["I", "O", "P", "R", "T", "C"].map(function (k) {
      var items = u.aspects[k] || [];
      return "<dt>" + k + " · " + ASPECT_NAMES[k] + "</dt><dd>" + (items.length ? "<ul>" + items.map(function (s) {
        return "<li>" + esc(s) + "</li>"; }).join("") + "</ul>" : '<span class="muted">—</span>') + "</dd>";
    }).join("");
    var vr = function (name) {
      return "<tr><th scope=\"row\">" + name + "</th>" + u.variability[name].map(function (p) {
        return '<td class="num">' + (+p).toFixed(2) + "</td>"; }).join("") + "</tr>";
    };
    var ix = u.indices || {};
    box.innerHTML = '<h2 id="unit-details-heading" data-unit-detail="' + esc(u.id) + '">' + esc(u.id) + " · " + esc(u.name) + "</h2>" +
      (u.description ? "<p>" + esc(u.description) + "</p>" : "") +
      "<dl>" + (u.subsystem ? "<dt>subsystem</dt><dd>" + esc(u.subsystem) + "</dd>" : "") +
      (u.component ? "<dt>component</dt><dd>" + esc(u.component) + "</dd>" : "") + asp +
      "<dt>fed by</dt><dd>" + names(u.in, u.in_more) + "</dd><dt>feeds</dt><dd>" + names(u.out, u.out_more) + "</dd></dl>" +
      "<h3>Variability (probability of each condition state)</h3><table class=\"data\"><thead><tr><th></th>" +
      states.map(function (s) { return '<th class="num">' + esc(s) + "</th>"; }).join("") + "</tr></thead><tbody>" +
      vr("timing") + vr("precision") + "</tbody></table>" +
      "<h3>Indices</h3><dl><dt>variability A</dt><dd>" + fmt(ix.variability || 0) + "</dd><dt>influence EC</dt><dd>" +
      fmt(ix.influence_centrality || 0) + "</dd><dt>coupling loss CL</dt><dd>" + fmt(ix.coupling_loss || 0) +
      "</dd><dt>coupling index κ</dt><dd>" + fmt(ix.coupling_index || 0) + "</dd></dl>";
  }

  /* ---------- asset page ---------- */
  function assetPage() {
    var root = document.getElementById("asset");
    var id = root.dataset.assetId;
    var state = { version: null, loading: false, again: false, asset: null };
    api("/v1/assets/" + encodeURIComponent(id)).then(function (r) {
      if (r.status === 404) { notFound("This asset"); return; }
      if (!r.ok) { root.innerHTML = '<p class="error">' + esc(problem(r)) + "</p>"; return; }
      state.asset = r.data;
      document.title = r.data.name + " · Resonance";
      root.innerHTML = assetSkeleton(r.data);
      refresh(id, state).then(function () { listen(id, state); });
    });
  }

  function assetSkeleton(a) {
    var sys = a.system_id ? ' · system <a href="/ui/systems/' + encodeURIComponent(a.system_id) + '">' + esc(a.system_id) + "</a>" : "";
    return "<h1>" + esc(a.name) + '</h1><p class="lead">asset <code>' + esc(a.id) + "</code>" + sys +
      (a.fleet ? ' · fleet <a href="/ui/fleets/' + encodeURIComponent(a.fleet) + '">' + esc(a.fleet) + "</a>" : "") + '</p><p class="status" id="live-status">connecting…</p>' +
      /* what a screen reader hears: only what changed since the page last drew (asset-live), never each poll */
      '<div class="sr-only" id="asset-live" aria-live="polite" aria-atomic="true"></div>' +
      '<div id="system-rul"></div><h2>Open alerts</h2><div id="asset-alerts"><p class="muted">Loading alerts…</p></div><div id="components">' +
      a.components.map(function (c) {
        /* a component is collapsible: its heading and a line of its figures stay when it is closed */
        return '<section class="component" data-component="' + esc(c.id) + '"><details data-slot="component-details" open><summary>' +
          "<h2>Component " + esc(c.id) +
          (c.unit_id ? ' <span class="muted">(unit ' + (a.system_id ? '<a data-slot="unit-link" href="/ui/systems/' +
            encodeURIComponent(a.system_id) + "#unit-" + encodeURIComponent(c.unit_id) + '">' + esc(c.unit_id) + "</a>" : esc(c.unit_id)) + ")</span>" : "") + ' <span class="muted">· ' + esc(c.method) + ", " +
          '<span data-slot="n-particles">' + c.n_particles + '</span> particles</span> <span data-slot="rank"></span></h2>' +
          '<span class="muted" data-slot="component-line"></span></summary>' + componentSettings(c) +
          '<div data-slot="lives"></div><div class="summary"></div><div data-slot="ess"></div><div class="charts">' +
          '<div class="chart stack" data-slot="crack-stack"><div data-slot="crack"></div><div data-slot="loads"></div>' +
          '<div data-slot="crack-table"></div><div data-slot="forecast-table"></div><div data-slot="life-table"></div><div data-slot="loads-table"></div></div>' +
          '<div class="chart" data-slot="rul"></div>' +
          '<div class="chart" data-slot="reliability"></div></div><div data-slot="duty"></div>' +
          '<h3>Parameter and disturbance posteriors</h3>' +
          '<div class="params"><div class="chart" data-slot="post-table"></div><div class="chart" data-slot="log10_c"></div>' +
          '<div class="chart" data-slot="m"></div><div class="chart" data-slot="u"></div></div></details></section>';
      }).join("") + "</div>";
  }

  /* where the component's prior came from and how its disturbance moves (docs/fleets.md, docs/estimation.md) */
  function componentSettings(c) {
    var model = c.model || {}, est = c.estimator || {}, prior = model.prior || {}, src = c.prior_source;
    var from = src ? 'fleet <a href="/ui/fleets/' + encodeURIComponent(src.fleet) + '">' + esc(src.fleet) + "</a> (fit <code>" + esc(String(src.fit_id).slice(0, 8)) + "</code>" +
      (src.fitted_at ? ", " + esc(src.fitted_at.slice(0, 10)) : "") + ")"
      : prior.paris ? "a joint (log<sub>10</sub> C, m) prior" : "independent log<sub>10</sub> C and m priors";
    var moves;
    if (c.method !== "pf_upi" && c.method !== "coupling_aware") moves = "none";
    else if (!c.disturbance_scale) moves = "none (scale 0)";
    else if (est.disturbance_memory_cycles) {
      moves = "mean-reverting, sd " + fmt(c.disturbance_scale) + ", memory " + cyc(est.disturbance_memory_cycles) + " cycles";
    } else {
      moves = (c.method === "pf_upi" ? "random walk, " : "decaying per reading, ") + fmt(c.disturbance_scale) +
        " per " + cyc(model.reference_cycles) + " cycles";
    }
    return '<p class="muted" data-slot="settings">Prior: ' + from + " · disturbance: " + moves +
      " · Liu–West kernel: " + esc(est.liu_west || "–") + "</p>";
  }

  function refresh(id, st) {
    if (st.loading) { st.again = true; return Promise.resolve(); }
    st.loading = true;
    var base = "/v1/assets/" + encodeURIComponent(id);
    loadAlerts("asset-alerts", id, st.asset && st.asset.name);
    var duty = document.getElementById("asset").dataset.dutyFragment;
    return Promise.all([
      getAll(base + "/history"), getAll(base + "/measurements"),
      api(base + "/rul?quantiles=" + QUANTILES.join(",")), api(base + "/state"), getAll(base + "/loads"), api(duty)
    ]).then(function (r) {
      if (r.some(function (x) { return x.status === 404; })) { notFound("This asset"); return; }
      drawAsset(st.asset, r[0].data.items, r[1].data.items, r[2].data, r[3].data, r[4].ok ? r[4].data.items : [],
                r[5].ok ? r[5].data : null, st);
    }).finally(function () {
      st.loading = false;
      if (st.again) { st.again = false; return refresh(id, st); }
    });
  }

  /* Server-sent events read with fetch, so the key goes in a header and never in a URL (an
   * EventSource cannot set one). Like an EventSource it parses "event:", "data:" and "retry:"
   * fields and reconnects after the stream ends (the server ends each after five minutes). */
  function eventStream(url, on) {
    var retry = 1500, closed = false, ctrl = null;
    function dispatch(block) {
      var type = "message", data = [];
      block.split("\n").forEach(function (line) {
        if (!line || line.charAt(0) === ":") return;
        var colon = line.indexOf(":"), field = colon < 0 ? line : line.slice(0, colon);
        var value = colon < 0 ? "" : line.slice(colon + 1).replace(/^ /, "");
        if (field === "event") type = value;
        else if (field === "data") data.push(value);
        else if (field === "retry" && /^\d+$/.test(value)) retry = parseInt(value, 10);
      });
      if (data.length && on[type]) on[type](data.join("\n"));
    }
    function read(res) {
      var reader = res.body.getReader(), decoder = new TextDecoder(), buf = "";
      function next() {
        return reader.read().then(function (chunk) {
          if (chunk.done || closed) return;
          buf += decoder.decode(chunk.value, { stream: true }).replace(/\r\n?/g, "\n");
          var cut;
          while ((cut = buf.indexOf("\n\n")) >= 0) {
            dispatch(buf.slice(0, cut));
            buf = buf.slice(cut + 2);
            if (closed) return;
          }
          return next();
        });
      }
      return next();
    }
    function again() {
      if (closed) return;
      if (on.error) on.error();
      setTimeout(connect, retry);
    }
    function connect() {
      if (closed) return;
      ctrl = new AbortController();
      fetch(url, { headers: headers({ Accept: "text/event-stream" }), cache: "no-store", signal: ctrl.signal })
        .then(function (res) {
          if (res.status === 401 && needsKey) {
            forgetKey();
            return askKey("That key was refused (401). Enter a valid key.").then(connect);
          }
          if (res.status === 404) { if (on.missing) on.missing(); return; }
          if (!res.ok || !res.body) return again();
          return read(res).then(again);
        })
        .catch(again);
    }
    connect();
    return { close: function () { closed = true; if (ctrl) ctrl.abort(); } };
  }

  /* the status line: live or not, and when the last reading arrived (the time a user reads, not a version) */
  function liveText(st) {
    var r = st.lastReading;
    var when = r ? "last reading received " + new Date(r.received_at).toLocaleString("en-GB", { dateStyle: "medium", timeStyle: "medium" }) +
      " (" + r.component + " at " + cyc(r.cycles) + " cycles)" : "no reading yet";
    return (st.live ? "live — " : "") + when;
  }

  function listen(id, st) {
    var status = document.getElementById("live-status");
    var es = eventStream("/ui/assets/" + encodeURIComponent(id) + "/events", {
      version: function (data) {
        var v = JSON.parse(data).version;
        var changed = st.version !== null && v !== st.version;
        st.version = v;
        st.live = true;
        document.getElementById("asset").dataset.version = v;
        status.className = "status live";
        status.textContent = liveText(st);
        if (changed) refresh(id, st);
      },
      gone: function () { es.close(); notFound("This asset"); },
      missing: function () { es.close(); notFound("This asset"); },
      error: function () { st.live = false; status.className = "status stale"; status.textContent = "reconnecting to live updates…"; }
    });
    window.addEventListener("beforeunload", function () { es.close(); });
  }

  /* components whose 5 % RUL quantile comes first stand first; past the first two, a component starts closed */
  var OPEN_COMPONENTS = 2;
  function q05Of(cr) { return cr && cr.rul_cycles.quantiles["0.05"] != null ? cr.rul_cycles.quantiles["0.05"] : Infinity; }

  function orderComponents(asset, rul, st) {
    var box = document.getElementById("components");
    var order = asset.components.map(function (c, i) {
      return { id: c.id, i: i, cr: rul.components.filter(function (x) { return x.id === c.id; })[0] };
    }).sort(function (a, b) { return q05Of(a.cr) - q05Of(b.cr) || a.i - b.i; });
    order.forEach(function (o, k) {
      var sec = box.querySelector('section[data-component="' + CSS.escape(o.id) + '"]');
      if (!sec) return;
      box.appendChild(sec);
      var rank = sec.querySelector('[data-slot="rank"]');
      rank.innerHTML = asset.components.length > 1 && k === 0 ? '<span class="badge warn" data-slot="first-to-fail">first to fail</span>' : "";
      if (!st.ordered && k >= OPEN_COMPONENTS) sec.querySelector("details").open = false;
    });
    st.ordered = true;
    return order;
  }

  function drawAsset(asset, history, measurements, rul, state, loads, duty, st) {
    var panels = null;
    if (duty) { panels = document.createElement("template"); panels.innerHTML = duty; }
    st = st || {};
    var latest = null;
    measurements.forEach(function (m) { if (!latest || m.received_at >= latest.received_at) latest = m; });
    st.lastReading = latest;
    var status = document.getElementById("live-status");
    if (st.version !== null && st.version !== undefined) status.textContent = liveText(st);
    var order = orderComponents(asset, rul, st);
    announceAsset(asset, measurements, rul, loads, order, st);
    var sysBox = document.getElementById("system-rul");
    if (asset.components.length > 1 && rul && rul.system) {
      var s = rul.system, first = order[0], fc = first.cr;
      var unit = asset.components.filter(function (c) { return c.id === first.id; })[0].unit_id;
      sysBox.innerHTML = '<div class="card"><strong>System (first failure of ' + asset.components.length + " components):</strong> RUL median " +
        cyc(s.rul_cycles.median) + " cycles, 90 % interval " + cyc(s.rul_cycles.quantiles["0.05"]) + " – " + cyc(s.rul_cycles.quantiles["0.95"]) +
        '. <span data-slot="first-to-fail-line">First to fail: <strong>' + esc(first.id) + "</strong>" + (unit ? " (unit " + esc(unit) + ")" : "") +
        (fc ? ", RUL 5 % " + cyc(q05Of(fc)) + " cycles, median " + cyc(fc.rul_cycles.median) + " cycles" : "") + ".</span> " +
        '<span class="muted">Components are listed first to fail first.</span></div>';
    }
    asset.components.forEach(function (c) {
      var sec = document.querySelector('section[data-component="' + CSS.escape(c.id) + '"]');
      if (!sec) return;
      var hist = history.filter(function (h) { return h.component === c.id; });
      var meas = measurements.filter(function (m) { return m.component === c.id; });
      var cs = state.components.filter(function (x) { return x.id === c.id; })[0];
      var cr = rul.components.filter(function (x) { return x.id === c.id; })[0];
      var recs = loads.filter(function (x) { return x.component === c.id; });
      var crit = c.model && c.model.critical_crack_m ? c.model.critical_crack_m : (cs ? cs.crack_m.mean + cs.margin_m.mean : null);
      var clock = cs ? clockOf(cs) : null;
      var lookData = panels && panels.content.querySelector('[data-outlook="' + CSS.escape(c.id) + '"]');
      var look = lookData ? JSON.parse(lookData.textContent) : null;
      /* the crack chart and the load history under it share one cycle axis, from 0 to the end of life's 95 % quantile
       * (or the clock, the last reading, a record: whichever is latest) */
      var top = clock || 0;
      hist.concat(meas, recs).forEach(function (x) { top = Math.max(top, x.cycles); });
      var future = look ? futureEnd(look) : null;
      if (future != null) top = Math.max(top, future);
      var axis = { min: 0, max: top > 0 ? top * 1.02 : 1 };
      currentRul[c.id] = cr;
      var marks = placeLives(sec, c.id, panels);
      if (cs) sec.querySelector('[data-slot="n-particles"]').textContent = cs.n_particles;
      drawSummary(sec.querySelector(".summary"), cs, cr, crit);
      drawEss(sec.querySelector('[data-slot="ess"]'), cs);
      componentLine(sec.querySelector('[data-slot="component-line"]'), cs, cr, crit);
      drawCrack(sec, c, hist, meas, cs, crit, axis, marks, look, cr);
      drawLoads(sec, c, recs, clock, axis, cr);
      if (panels) placeDuty(sec, asset.id, c.id, panels);
      drawRul(sec.querySelector('[data-slot="rul"]'), c, cr, look);
      drawReliability(sec.querySelector('[data-slot="reliability"]'), c, cr);
      drawPosteriors(sec, c, hist, cs);
    });
  }

  /* the polite live region says what changed for the reader since the last drawing: new or retracted readings,
   * a new load record, a renewal, the RUL median's move, a new first to fail; nothing on the first drawing */
  function announceAsset(asset, measurements, rul, loads, order, st) {
    var now = {}, said = [];
    asset.components.forEach(function (c) {
      var meas = measurements.filter(function (m) { return m.component === c.id; });
      var cr = rul.components.filter(function (x) { return x.id === c.id; })[0];
      now[c.id] = { n: meas.length, last: meas[meas.length - 1], median: cr ? cr.rul_cycles.median : null, life: cr ? cr.life || 1 : 1,
                    loads: loads.filter(function (x) { return x.component === c.id; }) };
    });
    var before = st.seen;
    st.seen = now;
    var first = order.length ? order[0].id : null, wasFirst = st.firstToFail;
    st.firstToFail = first;
    if (!before) return;
    asset.components.forEach(function (c) {
      var a = before[c.id], b = now[c.id], parts = [];
      if (!a || !b) return;
      if (b.n > a.n && b.last) {
        parts.push((b.n - a.n === 1 ? "new reading " : (b.n - a.n) + " new readings, the last ") + (b.last.value * 1000).toFixed(2) + " mm at " +
                   cyc(b.last.cycles) + " cycles" + (TREATED[b.last.treatment] ? " (" + b.last.treatment + ")" : ""));
      } else if (b.n < a.n) parts.push((a.n - b.n === 1 ? "a reading" : a.n - b.n + " readings") + " retracted");
      if (b.life > a.life) parts.push("life " + b.life + " started");
      if (b.loads.length > a.loads.length) {
        var r = b.loads.slice().sort(function (x, y) { return x.cycles - y.cycles; })[b.loads.length - 1];
        parts.push("new load record, " + loadText(loadOf(r.load)) + " from " + cyc(r.cycles) + " cycles");
      }
      if (a.median !== b.median && (a.median != null || b.median != null)) parts.push("RUL median " + cyc(a.median) + " → " + cyc(b.median) + " cycles");
      if (parts.length) said.push(c.id + ": " + parts.join("; "));
    });
    if (asset.components.length > 1 && wasFirst && first !== wasFirst) said.push(first + " is now the first to fail");
    if (said.length) document.getElementById("asset-live").textContent = said.join(". ") + ".";
  }

  /* where the forecast ends on the cycle axis: the end of life's 95 % quantile, else (the crack may never reach
   * its critical length) twice the median's distance from the clock, else nothing */
  function futureEnd(look) {
    var e = look.eol_cycles;
    if (e.q95 != null) return e.q95;
    if (e.q50 != null) return look.as_of_cycles + 2 * (e.q50 - look.as_of_cycles);
    return null;
  }

  /* a component's figures on one line, which stays in sight when it is closed */
  function componentLine(box, cs, cr, crit) {
    if (!box) return;
    var q = cr ? cr.rul_cycles.quantiles : {};
    box.textContent = (cr ? "RUL 5 % " + cyc(q["0.05"]) + " · median " + cyc(cr.rul_cycles.median) + " cycles" : "") +
      (cs && crit ? " · crack " + Math.round(cs.crack_m.mean / crit * 100) + " % of critical" : "");
  }

  /* a clumped posterior: few particles carry the weight, so the bands and the RUL rest on few distinct values */
  var ESS_WARNING = 0.1;
  function drawEss(box, cs) {
    if (!box) return;
    if (!cs || !(cs.ess < ESS_WARNING * cs.n_particles)) { box.innerHTML = ""; return; }
    var share = cs.ess / cs.n_particles;
    box.innerHTML = '<p class="warn" data-slot="ess-warning" role="note"><strong>Clumped posterior:</strong> its effective sample size is ' +
      Math.round(cs.ess).toLocaleString("en-GB") + " of " + cs.n_particles.toLocaleString("en-GB") + " particles (" + (share * 100).toFixed(1) +
      " %, under " + ESS_WARNING * 100 + " %). A few particles carry most of the weight, so the bands, the RUL and its histogram rest on few " +
      "distinct values and are likely too narrow; more readings, more particles or a reading that is not an outlier spread it again " +
      "(docs/estimation.md).</p>";
  }

  function drawSummary(box, cs, cr, crit) {
    if (!cs) return;
    var q = cr ? cr.rul_cycles.quantiles : {};
    box.innerHTML = '<p class="card">last reading at <strong>' + cyc(cs.cycles) + " cycles</strong>: crack " + mm(cs.crack_m.mean) + " (95 %: " +
      mm(cs.crack_m.q025) + " – " + mm(cs.crack_m.q975) + "), critical " + mm(crit) + ", margin " + mm(cs.margin_m.mean) +
      '; clock <strong data-slot="clock">' + cyc(clockOf(cs)) + " cycles</strong>" +
      (cr ? ": RUL median <strong>" + cyc(cr.rul_cycles.median) + " cycles</strong>, 90 % interval " + cyc(q["0.05"]) + " – " + cyc(q["0.95"]) +
        (cr.assumed_duty ? ', <span data-slot="assumed-duty">' + esc(dutyWords(cr.assumed_duty)) + "</span>" : "") +
        (cr.eol_cycles && cr.eol_cycles.median != null ? '; end of life at about <strong data-slot="eol">' + cyc(cr.eol_cycles.median) + " cycles</strong> (90 %: " +
          cyc(cr.eol_cycles.quantiles["0.05"]) + " – " + (cr.eol_cycles.quantiles["0.95"] == null ? "never" : cyc(cr.eol_cycles.quantiles["0.95"])) + ")" : "") : "") +
      (cs.outside_validity ? ' <span class="risk-high">outside the geometry\'s validity range</span>' : "") + "</p>";
  }

  /* the component's lives from the server's fragment (docs/ui.md): the life now and a removed unit under
   * the heading, the particle count as created and now in the settings line, the renewals and
   * reconfigurations as a table under the crack chart; their marks for the chart are returned */
  function placeLives(sec, cid, panels) {
    var fresh = panels && panels.content.querySelector('[data-lives="' + CSS.escape(cid) + '"]');
    if (!fresh) return [];
    var data = fresh.querySelector("[data-life-marks]");
    var slot = sec.querySelector('[data-slot="lives"]'), settings = sec.querySelector('[data-slot="settings"]');
    slot.innerHTML = "";
    slot.appendChild(fresh.querySelector('[data-slot="life"]'));
    slot.dataset.life = fresh.dataset.life;
    var held = settings.querySelector('[data-slot="particles"]');
    if (held) held.remove();
    settings.appendChild(fresh.querySelector('[data-slot="particles"]'));
    var table = sec.querySelector('[data-slot="life-table"]');
    table.innerHTML = "";
    table.appendChild(fresh.querySelector('[data-slot="life-records"]'));
    return data ? JSON.parse(data.textContent) : [];
  }

  /* a renewal and a reconfiguration on the cycle axis: solid green and dash-dotted purple vertical
   * rules (the critical length is a dashed red horizontal one) */
  var MARKS = { renewal: { stroke: "#2e7d32", dash: "none", width: 1.8, legend: "renewal" },
                reconfiguration: { stroke: "#7b3fa0", dash: "7 3 2 3", width: 1.6, legend: "reconfiguration" },
                rate_shift: { stroke: "#00838f", dash: "2 2", width: 1.6, legend: "undeclared rate shift (detected)" } };

  /* the undeclared changes of growth rate the readings detected (estimator.shift; docs/estimation.md
   * "Undeclared shifts"): a dotted teal rule at the reading that found each, its size in the label */
  function shiftMarks(hist) {
    return hist.filter(function (h) { return h.rate_shift; }).map(function (h) {
      var s = h.rate_shift, lo = s.change_between_cycles[0], hi = s.change_between_cycles[1];
      return { kind: "rate_shift", cycles: s.cycles, label: "rate × " + s.ratio.toFixed(2),
               tip: "undeclared change of growth rate detected at " + cyc(s.cycles) + " cycles: rate × " + s.ratio.toFixed(2) +
                    " (90 % " + s.ratio_interval[0].toFixed(2) + " – " + s.ratio_interval[1].toFixed(2) + "), changed between " +
                    cyc(lo) + " and " + cyc(hi) + " cycles" };
    });
  }

  /* points of each life, a null between two lives, so that no line joins one life to the next */
  function byLife(hist, f) {
    var out = [];
    hist.forEach(function (h, i) {
      if (i && (h.life || 1) !== (hist[i - 1].life || 1)) out.push(null);
      out.push([h.cycles, f(h)]);
    });
    return out;
  }

  /* how a reading was applied, as the crack chart draws it: a forced one (applied as it is, whatever the guards
   * said) as a red ring, a robust one (an outlier applied with the heavy-tailed likelihood) as a dashed amber ring */
  var TREATED = { forced: { color: "#b3261e", dash: "", label: "forced reading (applied as it is)" },
                  robust: { color: "#c77700", dash: "2 1.5", label: "robust reading (outlier, heavy-tailed likelihood)" } };
  var FORECAST = { fill: "rgba(199, 119, 0, 0.17)", stroke: "#b26a00", eol: "#8a4b08" };

  function drawCrack(sec, c, hist, meas, cs, crit, axis, marks, look, cr) {
    var box = sec.querySelector('[data-slot="crack"]'), tableBox = sec.querySelector('[data-slot="crack-table"]');
    var fcBox = sec.querySelector('[data-slot="forecast-table"]');
    marks = (marks || []).concat(shiftMarks(hist));
    var mean = byLife(hist, function (h) { return h.crack_m.mean * 1000; });
    var up = byLife(hist, function (h) { return h.crack_m.q975 * 1000; });
    var lo = byLife(hist, function (h) { return h.crack_m.q025 * 1000; });
    var pts = meas.map(function (m) { return [m.cycles, m.value * 1000]; });
    var layers = [
      { type: "band", series: "band-95", upper: up, lower: lo },
      { type: "line", series: "posterior-mean", points: mean, stroke: "#1f5fa8" },
      { type: "points", series: "measurements", points: pts, r: 3.2,
        classes: meas.map(function (m) { return TREATED[m.treatment] ? "treated " + m.treatment : ""; }),
        tip: function (p, i) {
          var t = meas[i].treatment;
          return "measured " + p[1].toFixed(3) + " mm at " + cyc(p[0]) + " cycles" + (TREATED[t] ? " (" + TREATED[t].label + ")" : "");
        } }
    ];
    var fc = look ? forecastPaths(look, axis) : null;
    if (fc) {
      layers.unshift({ type: "band", series: "forecast", upper: fc.upper, lower: fc.lower, fill: FORECAST.fill });
      layers.push({ type: "line", series: "forecast-median", points: fc.median, stroke: FORECAST.stroke, dash: "6 3", width: 1.8 });
    }
    if (crit != null) layers.push({ type: "hline", series: "critical-length", y: crit * 1000, label: "critical a_c = " + (crit * 1000).toFixed(2) + " mm",
                                    labelAt: fc ? "left" : "right" });  /* clear of where the forecast meets it */
    if (fc && fc.eol.q50 != null) {
      layers.push({ type: "interval", series: "eol-90", y: look.critical_crack_m * 1000, x0: fc.eol.q05, x1: fc.eol.q95, stroke: FORECAST.eol,
                    tip: "end of life, 90 % interval: " + cyc(fc.eol.q05) + " – " + (fc.eol.q95 == null ? "never" : cyc(fc.eol.q95)) + " cycles" });
      layers.push({ type: "vline", series: "eol-median", x: fc.eol.q50, label: "end of life ≈ " + cyc(fc.eol.q50), stroke: FORECAST.eol, dash: "none",
                    width: 1.6, tip: "end of life, median: " + cyc(fc.eol.q50) + " cycles" });
    }
    if (cs && clockOf(cs) > cs.cycles) layers.push({ type: "vline", series: "clock", x: clockOf(cs), tip: "clock " + cyc(clockOf(cs)) + " cycles" });
    marks.forEach(function (mk) {
      var look_ = MARKS[mk.kind] || MARKS.reconfiguration;
      layers.push({ type: "vline", series: mk.kind, cls: "life-mark", x: mk.cycles, label: mk.label, tip: mk.tip,
                    stroke: look_.stroke, dash: look_.dash, width: look_.width });
    });
    var lives = hist.length ? hist[hist.length - 1].life || 1 : 1;
    var duty = cr && cr.assumed_duty ? dutyWords(cr.assumed_duty) : "";
    var alt = "Crack length against load cycles for component " + c.id + ": " + meas.length + " measurements" +
      (cs ? ", posterior mean now " + mm(cs.crack_m.mean) + " at " + cyc(cs.cycles) + " cycles" : "") +
      (crit != null ? ", critical length " + mm(crit) : "") +
      (fc && fc.eol.q50 != null ? "; the forecast" + (duty ? " (" + duty + ")" : "") + " reaches the critical length at " + cyc(fc.eol.q50) +
        " cycles (median), 90 % between " + cyc(fc.eol.q05) + " and " + (fc.eol.q95 == null ? "never" : cyc(fc.eol.q95)) + " cycles" : "") +
      (lives > 1 ? ", in life " + lives + " (each life drawn on its own)" : "") +
      (marks.length ? "; marked on the cycle axis: " + marks.map(function (mk) {
          return (mk.kind === "rate_shift" ? "undeclared rate shift, " : "") + mk.label + " at " + cyc(mk.cycles) + " cycles"; }).join(", ") +
        (marks.some(function (mk) { return mk.kind !== "rate_shift"; }) ? " (listed under Renewals and reconfigurations)" : "") : "") + ".";
    var legend = [
      { kind: "line", color: "#1f5fa8", label: "posterior mean" }, { kind: "band", label: "95 % credible band" },
      { kind: "point", label: "measurements" }];
    ["forced", "robust"].forEach(function (t) {
      if (meas.some(function (m) { return m.treatment === t; })) legend.push({ kind: "ring", color: TREATED[t].color, dash: TREATED[t].dash, label: TREATED[t].label });
    });
    legend.push({ kind: "line", color: "#b3261e", dash: "6 4", label: "critical length" });
    if (fc) {
      legend.push({ kind: "line", color: FORECAST.stroke, dash: "6 3", label: "forecast median" + (duty ? " (" + duty + ")" : "") },
                  { kind: "band", fill: FORECAST.fill, label: "90 % predictive band" });
      if (fc.eol.q50 != null) legend.push({ kind: "vline", color: FORECAST.eol, label: "end of life: median" },
                                          { kind: "interval", color: FORECAST.eol, label: "end of life: 90 % interval" });
    }
    ["renewal", "reconfiguration", "rate_shift"].forEach(function (k) {
      if (marks.some(function (mk) { return mk.kind === k; })) {
        legend.push({ kind: "vline", color: MARKS[k].stroke, dash: MARKS[k].dash === "none" ? "" : MARKS[k].dash, label: MARKS[k].legend });
      }
    });
    box.innerHTML = "<h3>Crack length vs cycles</h3>" + C.xy({
      id: "crack-" + c.id, chart: "crack", alt: alt, x: { label: "load cycles N (cycles)", min: axis.min, max: axis.max }, y: { label: "crack length a (mm)" },
      layers: layers, legend: legend
    });
    var multi = hist.some(function (h) { return (h.life || 1) > 1; });
    tableBox.innerHTML = C.table("Data table (" + hist.length + " posterior rows, " + meas.length + " measurements)",
      ["cycles"].concat(multi ? ["life"] : [], ["measured (mm)", "posterior mean (mm)", "2.5 % (mm)", "97.5 % (mm)"]),
      hist.map(function (h) {
        var m = meas.filter(function (x) { return x.cycles === h.cycles; })[0];
        return [h.cycles].concat(multi ? [String(h.life || 1)] : [],
          [m ? m.value * 1000 : "–", h.crack_m.mean * 1000, h.crack_m.q025 * 1000, h.crack_m.q975 * 1000]);
      }));
    fcBox.innerHTML = look ? C.table("Forecast table (" + look.levels_m.length + " crack lengths, cycles at which the crack reaches each)",
      ["crack (mm)", "5 % reach it by (cycles)", "median (cycles)", "95 % reach it by (cycles)"],
      look.levels_m.map(function (a, k) {
        var at = function (v) { return v == null ? "never" : look.as_of_cycles + v; };
        return [a * 1000, at(look.cycles.q05[k]), at(look.cycles.q50[k]), at(look.cycles.q95[k])];
      })) : "";
  }

  /* the forecast band from the server's outlook (docs/ui.md): the crack's 95 % quantile reaches a_k when 5 % of the
   * particles have, its median when half have, its 5 % quantile when 95 % have; a quantile that never reaches a_k
   * runs off the chart's right edge */
  function forecastPaths(look, axis) {
    var clock = look.as_of_cycles, cy = look.cycles, upper = [], lower = [], median = [];
    look.levels_m.forEach(function (a, k) {
      var y = a * 1000;
      upper.push([cy.q05[k] == null ? axis.max : clock + cy.q05[k], y]);
      lower.push([cy.q95[k] == null ? axis.max : clock + cy.q95[k], y]);
      if (cy.q50[k] != null) median.push([clock + cy.q50[k], y]);
    });
    return { upper: upper, lower: lower, median: median, eol: look.eol_cycles };
  }

  function drawRul(box, c, cr, look) {
    if (!cr) { box.innerHTML = ""; return; }
    /* the outlook's histogram stops at the 99.5 % quantile, so a long tail does not squash it into three bars */
    var hg = look ? look.histogram : cr.histogram, bars = [];
    for (var i = 0; i < hg.counts.length; i++) bars.push([hg.edges[i], hg.edges[i + 1], hg.counts[i]]);
    var q = cr.rul_cycles.quantiles;
    var qs = look ? { q05: hg.q05, q50: hg.q50, q95: hg.q95 } : { q05: q["0.05"], q50: cr.rul_cycles.median, q95: q["0.95"] };
    var alt = "Histogram of the remaining useful life of " + c.id + ": median " + cyc(qs.q50) + " cycles, 90 % interval " +
      cyc(qs.q05) + " to " + cyc(qs.q95) + " cycles" + (cr.censored_fraction > 0 ? ", " + pct(cr.censored_fraction) + " beyond the horizon" : "") +
      (look && hg.beyond > 0 ? "; drawn up to " + cyc(hg.edges[hg.edges.length - 1]) + " cycles, " + pct(hg.beyond) + " lies beyond" : "") + ".";
    var markers = [["q05", "5 %", "5 % quantile"], ["q50", "median", "median"], ["q95", "95 %", "95 % quantile"]].filter(function (m) {
      return qs[m[0]] != null && (!bars.length || qs[m[0]] <= bars[bars.length - 1][1]);
    }).map(function (m) {
      return { type: "vline", series: "rul-quantile", marker: m[0], x: qs[m[0]], label: m[1], tip: m[2] + ": " + cyc(qs[m[0]]) + " cycles",
               stroke: m[0] === "q50" ? "#17324f" : "#5b6670", dash: m[0] === "q50" ? "none" : "4 3", width: m[0] === "q50" ? 2 : 1.4 };
    });
    var notes = [];
    if (look && hg.beyond > 0) notes.push('<span data-slot="rul-beyond">+' + pct(hg.beyond) + " beyond " + cyc(hg.edges[hg.edges.length - 1]) +
      " cycles (the 99.5 % quantile), not drawn</span>");
    if (look && hg.never > 0) notes.push('<span data-slot="rul-never">' + pct(hg.never) + " never reaches the critical length</span>");
    box.innerHTML = "<h3>Remaining useful life distribution</h3>" + C.xy({
      id: "rul-" + c.id, chart: "rul-histogram", alt: alt, x: { label: "remaining useful life (cycles)" },
      y: { label: "probability per bin (fraction)", min: 0 },
      layers: [{ type: "bars", series: "rul-histogram", bars: bars }].concat(markers),
      legend: [{ kind: "vline", color: "#17324f", label: "median " + cyc(qs.q50) }, { kind: "vline", color: "#5b6670", dash: "4 3",
                 label: "5 % and 95 % quantiles " + cyc(qs.q05) + " / " + cyc(qs.q95) }]
    }) + (notes.length ? '<p class="muted chart-note">' + notes.join("; ") + ".</p>" : "") +
      C.table("Data table (" + bars.length + " bins)", ["from (cycles)", "to (cycles)", "probability"], bars);
  }

  function drawReliability(box, c, cr) {
    if (!cr) { box.innerHTML = ""; return; }
    var pts = cr.reliability.map(function (p) { return [p.cycles, p.r]; });
    var alt = "Reliability R(t) of " + c.id + ", the probability of surviving t more cycles, from 1 now to " +
      (pts.length ? pts[pts.length - 1][1].toFixed(2) : "–") + " at " + (pts.length ? cyc(pts[pts.length - 1][0]) : "–") + " cycles.";
    box.innerHTML = "<h3>Reliability R(t)</h3>" + C.xy({
      id: "rel-" + c.id, chart: "reliability", alt: alt, x: { label: "cycles from now t (cycles)", min: 0 },
      y: { label: "R(t) = P(no failure by t) (probability)", min: 0, max: 1.02 },
      layers: [{ type: "line", series: "reliability", points: pts, stroke: "#2e7d32" }]
    }) + C.table("Data table (" + pts.length + " points)", ["t (cycles)", "R(t)"], pts);
  }

  function drawPosteriors(sec, c, hist, cs) {
    var tbl = sec.querySelector('[data-slot="post-table"]');
    if (cs) {
      var row = function (name, unit, s) {
        return "<tr><th scope=\"row\">" + name + "</th><td>" + esc(unit) + '</td><td class="num">' + fmt(s.mean) + '</td><td class="num">' + fmt(s.sd) +
          '</td><td class="num">' + fmt(s.q025) + " – " + fmt(s.q975) + "</td></tr>";
      };
      var u = cs.disturbance || {};
      tbl.innerHTML = "<h3>Posterior now (" + cyc(cs.cycles) + " cycles)</h3><table class=\"data\" data-table=\"posteriors\"><thead><tr><th>quantity</th><th>unit</th>" +
        '<th class="num">mean</th><th class="num">sd</th><th class="num">95 % interval</th></tr></thead><tbody>' +
        row("log<sub>10</sub> C", "log10(m/cycle/(MPa·√m)^m)", cs.log10_c) + row("m", "dimensionless", cs.m) +
        "<tr><th scope=\"row\">disturbance u</th><td>log-rate bias</td><td class=\"num\">" + fmt(u.u || 0) + '</td><td class="num">' +
        (u.se == null ? "–" : fmt(u.se)) + '</td><td class="num">' + (u.se == null ? "–" : fmt(u.u - 1.96 * u.se) + " – " + fmt(u.u + 1.96 * u.se)) + "</td></tr>" +
        '<tr><th scope="row">ESS</th><td>particles</td><td class="num">' + Math.round(cs.ess) + '</td><td></td><td class="num">of ' + cs.n_particles + "</td></tr></tbody></table>";
    }
    [["log10_c", "log₁₀ C", "log10 C (log10 units)"], ["m", "Paris exponent m", "m (dimensionless)"]].forEach(function (p) {
      var box = sec.querySelector('[data-slot="' + p[0] + '"]');
      var pts = byLife(hist, function (h) { return h[p[0]].mean; });
      box.innerHTML = "<h3>" + esc(p[1]) + " posterior</h3>" + C.xy({
        id: p[0] + "-" + c.id, chart: "posterior-" + p[0], width: 420, height: 240, alt: p[1] + " posterior mean and 95 % band after each measurement of " + c.id + ".",
        x: { label: "load cycles N (cycles)", min: 0 }, y: { label: p[2] },
        layers: [{ type: "band", series: p[0] + "-band-95", upper: byLife(hist, function (h) { return h[p[0]].q975; }),
                   lower: byLife(hist, function (h) { return h[p[0]].q025; }) },
                 { type: "line", series: p[0] + "-mean", points: pts }]
      });
    });
    var ub = sec.querySelector('[data-slot="u"]');
    var upts = hist.map(function (h) { return [h.cycles, h.disturbance.u]; });
    var withSe = hist.filter(function (h) { return h.disturbance.se != null; });
    ub.innerHTML = "<h3>Coupling disturbance u</h3>" + C.xy({
      id: "u-" + c.id, chart: "posterior-disturbance", width: 420, height: 240, alt: "Coupling disturbance estimate u (log growth-rate bias) after each measurement of " + c.id + ".",
      x: { label: "load cycles N (cycles)", min: 0 }, y: { label: "u (dimensionless)" },
      layers: [{ type: "band", series: "u-band-95", upper: withSe.map(function (h) { return [h.cycles, h.disturbance.u + 1.96 * h.disturbance.se]; }),
                 lower: withSe.map(function (h) { return [h.cycles, h.disturbance.u - 1.96 * h.disturbance.se]; }) },
               { type: "line", series: "u-mean", points: upts, stroke: "#7b3fa0" }]
    });
  }

  /* ---------- the duty: loads, the clock, the what-if forecast (SPEC §7, docs/duty.md) ---------- */
  var QUANTILES = [0.05, 0.5, 0.95];
  var LOAD_KINDS = {
    delta_p_n: { symbol: "ΔP", unit: "N", what: "force range" },
    delta_sigma_mpa: { symbol: "Δσ", unit: "MPa", what: "stress range" }
  };
  /* each component's RUL as the page shows it now, beside which a forecast is shown */
  var currentRul = {};

  function clockOf(cs) { return cs.as_of_cycles != null ? cs.as_of_cycles : cs.cycles; }

  /* {kind: value} → [kind, value], or null */
  function loadOf(obj) {
    for (var k in obj || {}) if (LOAD_KINDS[k] && obj[k] != null) return [k, +obj[k]];
    return null;
  }
  function loadText(l) { return l ? fmt(l[1]) + " " + LOAD_KINDS[l[0]].unit : "–"; }
  function share(s) { return (Math.round(s * 1000) / 10) + " %"; }

  /* a duty (assumed_duty's blocks) in words: "assumes 5,000 cycles at 15,000 N, then 13,200 N until failure" */
  function dutyWords(blocks) {
    if (!blocks || !blocks.length) return "";
    return "assumes " + blocks.map(function (b, i) {
      var what = b.spectrum ? "a spectrum of " + b.spectrum.map(function (e) { return share(e.share) + " at " + loadText(loadOf(e.load)); }).join(" and ")
        : loadText(loadOf(b.load));
      if (b.cycles == null) return what + " until failure";
      return cyc(b.cycles) + " cycles at " + what + (i === blocks.length - 1 ? ", then nothing (what survives is censored)" : "");
    }).join(", then ");
  }

  /* a load in another kind of the same mt geometry (ΔP = Δσ·B·W, docs/duty.md); null when there is no B·W */
  function inKind(l, kind, geometry) {
    if (!l) return null;
    if (l[0] === kind) return l[1];
    var bw = (geometry.width_m || 0) * (geometry.thickness_m || 0);
    if (!bw) return null;
    return kind === "delta_p_n" ? l[1] * 1e6 * bw : l[1] / (1e6 * bw);
  }

  /* the load history as a step plot under the crack chart: the creation load from cycle 0, each record's
   * load from its cycles on, to the clock (a usage record, at the load already holding, is a point only) */
  function drawLoads(sec, c, recs, clock, axis, cr) {
    var box = sec.querySelector('[data-slot="loads"]'), tableBox = sec.querySelector('[data-slot="loads-table"]');
    var model = c.model || {}, start = loadOf(model.load);
    if (!start) { box.innerHTML = ""; tableBox.innerHTML = ""; return; }
    var kind = start[0], k = LOAD_KINDS[kind], geometry = model.geometry || {};
    var steps = [[0, start[1]]], pts = [], shown = [];
    recs.slice().sort(function (a, b) { return a.cycles - b.cycles; }).forEach(function (r) {
      var v = inKind(loadOf(r.load), kind, geometry);
      if (v == null) return;
      pts.push([r.cycles, v]);
      shown.push(r);
      var last = steps[steps.length - 1];
      if (r.cycles === last[0]) last[1] = v;  /* a record at cycle 0 replaces the creation load */
      else if (v !== last[1]) steps.push([r.cycles, v]);
    });
    var end = Math.max(clock || 0, steps[steps.length - 1][0]);
    var segs = steps.map(function (p, i) { return [p[0], i + 1 < steps.length ? steps[i + 1][0] : end, p[1]]; });
    var said = segs.slice(0, 6).map(function (g) { return fmt(g[2]) + " " + k.unit + " from " + cyc(g[0]) + " cycles"; }).join(", ");
    var alt = "Load history of component " + c.id + ": " + said + (segs.length > 6 ? " and " + (segs.length - 6) + " more changes" : "") +
      ", to the clock at " + cyc(end) + " cycles; " + recs.length + (recs.length === 1 ? " load record." : " load records.");
    var layers = [{ type: "step", series: "load-history", points: steps, to: end, stroke: "#8a4b08" },
      { type: "points", series: "load-records", points: pts, r: 2.8, fill: "#8a4b08",
        tip: function (p, i) {
          var r = shown[i];
          return "record " + r.record_id + (r.id != null ? " (" + r.id + ")" : "") + ": from " + cyc(r.cycles) + " cycles at " + loadText(loadOf(r.load));
        } }];
    if (clock != null) layers.push({ type: "vline", series: "clock", x: clock, label: "clock " + cyc(clock), tip: "clock " + cyc(clock) + " cycles" });
    /* the duty the RUL assumes, from the clock on, dashed (one load until failure, unless a spectrum) */
    var assumed = cr && cr.assumed_duty && cr.assumed_duty.length === 1 && !cr.assumed_duty[0].spectrum ?
      inKind(loadOf(cr.assumed_duty[0].load), kind, geometry) : null;
    if (assumed != null && clock != null && axis.max > clock) {
      layers.push({ type: "line", series: "assumed-duty", points: [[clock, assumed], [axis.max, assumed]], stroke: "#8a4b08", dash: "5 4", width: 1.6 });
      alt = alt.replace(/\.$/, "; from the clock the RUL assumes " + fmt(assumed) + " " + k.unit + " until failure (dashed).");
    }
    box.innerHTML = '<h3 class="sub">Load history</h3>' + C.xy({
      id: "loads-" + c.id, chart: "load-history", height: 170, alt: alt,
      x: { label: "load cycles N (cycles)", min: axis.min, max: axis.max }, y: { label: k.what + " " + k.symbol + " (" + k.unit + ")", ticks: 3 },
      layers: layers
    });
    tableBox.innerHTML = C.table("Load history table (" + segs.length + (segs.length === 1 ? " step" : " steps") + ")",
      ["from (cycles)", "to (cycles)", k.symbol + " (" + k.unit + ")"], segs);
  }

  /* the component's duty panel from the server's fragment: placed once, then on every refresh only its
   * records and current load are swapped, so what the user typed and the forecast shown stay */
  function placeDuty(sec, assetId, cid, panels) {
    var slot = sec.querySelector('[data-slot="duty"]');
    var fresh = panels.content.querySelector('[data-duty="' + CSS.escape(cid) + '"]');
    if (!slot || !fresh) return;
    var held = slot.querySelector("[data-duty]"), form = held && held.querySelector("form[data-whatif]");
    var next = fresh.querySelector("form[data-whatif]");
    if (form && next && form.dataset.kind === next.dataset.kind) {
      held.querySelector('[data-slot="load-records"]').replaceWith(fresh.querySelector('[data-slot="load-records"]'));
      held.querySelector('[data-slot="current-load"]').replaceWith(fresh.querySelector('[data-slot="current-load"]'));
      form.dataset.current = next.dataset.current;
      var result = held.querySelector('[data-slot="whatif-result"]');
      if (result.querySelector("table") && !result.querySelector('[data-slot="whatif-stale"]')) {
        result.insertAdjacentHTML("beforeend", '<p class="muted" data-slot="whatif-stale">The asset has changed since this forecast: forecast again.</p>');
      }
      return;
    }
    slot.innerHTML = "";
    slot.appendChild(fresh);
    if (next) wireWhatIf(next, assetId, cid);
  }

  function rulCells(b, change) {
    var q = b.rul_cycles.quantiles, med = b.rul_cycles.median;
    return '<td class="num" data-label="median RUL (cycles)">' + (med == null ? "beyond the horizon" : cyc(med)) +
      (change ? '<span class="change" data-slot="whatif-change">' + change + "</span>" : "") + '</td><td class="num" data-label="90 % interval (cycles)">' +
      cyc(q["0.05"]) + " – " + (q["0.95"] == null ? "beyond the horizon" : cyc(q["0.95"])) + "</td>";
  }

  /* the forecast beside the RUL now: median and 90 % interval, the change in the median under it */
  function whatIfTable(now, fc) {
    var change = "";
    if (now && now.rul_cycles.median != null && fc.rul_cycles.median != null) {
      var d = fc.rul_cycles.median - now.rul_cycles.median, sign = d >= 0 ? "+" : "−";
      change = sign + cyc(Math.abs(d)) + (now.rul_cycles.median > 0 ? " (" + sign + (Math.abs(d) / now.rul_cycles.median * 100).toFixed(1) + " %)" : "");
    }
    return '<div class="scroll"><table class="data" data-table="whatif"><thead><tr><th scope="col">duty</th>' +
      '<th class="num" scope="col">median RUL (cycles)</th><th class="num" scope="col">90 % interval (cycles)</th></tr></thead><tbody>' +
      (now ? '<tr data-row="current"><th scope="row">now <span class="muted">' + esc(dutyWords(now.assumed_duty)) + "</span></th>" + rulCells(now) + "</tr>" : "") +
      '<tr data-row="forecast"><th scope="row">what-if <span class="muted">' + esc(dutyWords(fc.assumed_duty)) + "</span></th>" +
      rulCells(fc, change) + "</tr></tbody></table></div>" +
      '<p class="muted">Counted from the clock, ' + cyc(fc.as_of_cycles) + " cycles; nothing is stored.</p>";
  }

  /* the what-if form: a load (and optionally its cycles, then back to the current load) POSTed as a forecast */
  function wireWhatIf(form, assetId, cid) {
    var result = form.parentNode.querySelector('[data-slot="whatif-result"]');
    var button = form.querySelector('button[type="submit"]');
    function number(v) { return v === "" ? null : Number(v); }  /* what the user typed; the server judges it */
    form.addEventListener("submit", function (ev) {
      ev.preventDefault();
      var kind = form.dataset.kind, load = {}, back = {};
      load[kind] = number(form.elements.load.value);
      back[kind] = number(form.dataset.current || "");
      var n = form.elements.cycles.value.trim();
      var duty = n === "" ? [{ load: load }] : [{ cycles: number(n), load: load }, { load: back }];
      button.disabled = true;
      result.innerHTML = '<p class="status">Forecasting…</p>';
      api("/v1/assets/" + encodeURIComponent(assetId) + "/forecasts", {
        method: "POST", headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ future_duty: duty, component: cid, quantiles: QUANTILES })
      }).then(function (r) {
        if (r.status === 404) { notFound("This asset"); return; }
        if (!r.ok) {
          result.innerHTML = '<p class="error" role="alert" data-slot="whatif-error">' + esc(problem(r)) + "</p>";
          return;
        }
        var fc = r.data.components.filter(function (x) { return x.id === cid; })[0];
        result.innerHTML = fc ? whatIfTable(currentRul[cid], fc) : "";
      }).catch(function (e) {
        result.innerHTML = '<p class="error" role="alert" data-slot="whatif-error">The forecast failed: ' + esc(e.message || e) + "</p>";
      }).finally(function () { button.disabled = false; });
    });
  }

  /* ---------- shared with the other page scripts (fleets.js), which register their pages ---------- */
  var UI = window.ResonanceUI = {
    api: api, getAll: getAll, problem: problem, notFound: notFound, cyc: cyc, pct: pct, mm: mm,
    pages: { fleet: fleetPage, system: systemPage, asset: assetPage },
    /* more work for a page after its own start: {page kind: [functions]} */
    also: {}
  };

  /* ---------- start (after every deferred page script has registered) ---------- */
  document.addEventListener("DOMContentLoaded", function () {
    showAuth();
    var kind = body.dataset.page, start = UI.pages[kind], also = UI.also[kind] || [];
    if (!start && !also.length) return;
    var run = function () { if (start) start(); also.forEach(function (f) { f(); }); };
    if (needsKey && !getKey()) askKey().then(run); else run();
  });
})();
