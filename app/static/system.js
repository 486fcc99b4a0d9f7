/* Resonance dashboard: the system page's drawing (docs/ui.md, "System"): zoom and pan, coupling labels
   shown once the zoom makes them readable, a unit named in the address (#unit-<id>) selected and brought
   into view, and the assets bound to a unit listed in its details. ui.js calls init() and details(). */
(function () {
  "use strict";

  var MIN = 0.2, MAX = 3, STEP = 1.25;
  /* below this scale (screen px per drawing unit) the coupling labels are too small to read */
  var LABELS_FROM = 0.7;
  /* on a narrow screen the drawing starts at this scale and scrolls in its frame */
  var NARROW = 640, NARROW_ZOOM = 0.7;

  var state = null;

  function esc(s) {
    return String(s).replace(/[&<>"']/g, function (c) {
      return { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c];
    });
  }

  function clamp(z) { return Math.min(MAX, Math.max(MIN, z)); }

  function fitZoom() {
    var w = state.frame.clientWidth - 2;
    return clamp(Math.min(1, w / state.width));
  }

  /* the drawing at scale z, the point (px, py) of the frame (its client coordinates) kept in place */
  function zoomTo(z, px, py) {
    var s = state, old = s.zoom;
    z = clamp(z);
    if (px === undefined) { px = s.frame.clientWidth / 2; py = s.frame.clientHeight / 2; }
    var cx = (s.frame.scrollLeft + px) / old, cy = (s.frame.scrollTop + py) / old;
    s.zoom = z;
    s.svg.setAttribute("width", String(Math.round(s.width * z)));
    s.svg.setAttribute("height", String(Math.round(s.height * z)));
    s.frame.scrollLeft = Math.max(0, cx * z - px);
    s.frame.scrollTop = Math.max(0, cy * z - py);
    s.svg.classList.toggle("labels-hidden", z < LABELS_FROM);
    s.svg.dataset.zoom = z.toFixed(3);
    if (s.level) s.level.textContent = Math.round(z * 100) + " %" + (z < LABELS_FROM ? " · zoom in for the coupling labels" : "");
  }

  function bringIntoView(g) {
    var s = state, f = s.frame.getBoundingClientRect(), b = g.getBoundingClientRect();
    s.frame.scrollLeft += (b.left + b.width / 2) - (f.left + f.width / 2);
    s.frame.scrollTop += (b.top + b.height / 2) - (f.top + f.height / 2);
  }

  function fromAddress(select) {
    var h = window.location.hash;
    if (!h || h.indexOf("#unit-") !== 0) return;
    var uid = decodeURIComponent(h.slice(6));
    var g = state && [].slice.call(state.svg.querySelectorAll("g.unit")).filter(function (e) { return e.dataset.unitId === uid; })[0];
    if (!g) return;
    select(uid);
    bringIntoView(g);
    g.focus({ preventScroll: true });
  }

  function init(svg, select) {
    if (!svg) return;
    var frame = document.getElementById("drawing");
    var tools = document.getElementById("drawing-tools");
    var box = svg.viewBox.baseVal;
    state = { svg: svg, frame: frame, width: box.width, height: box.height, zoom: 1,
              level: document.getElementById("zoom-level") };
    svg.classList.add("zoomable");
    frame.classList.add("zoomable");
    frame.setAttribute("tabindex", "0");
    frame.setAttribute("aria-label", "FRAM drawing: + and − zoom, 0 fits, arrow keys scroll");
    zoomTo(window.innerWidth < NARROW ? NARROW_ZOOM : fitZoom(), 0, 0);
    if (tools) {
      tools.hidden = false;
      tools.addEventListener("click", function (ev) {
        var b = ev.target.closest("button[data-zoom]");
        if (!b) return;
        var k = b.dataset.zoom;
        if (k === "in") zoomTo(state.zoom * STEP);
        else if (k === "out") zoomTo(state.zoom / STEP);
        else if (k === "fit") zoomTo(fitZoom(), 0, 0);
        else zoomTo(1);
      });
    }
    frame.addEventListener("keydown", function (ev) {
      if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
      if (ev.key === "+" || ev.key === "=") { ev.preventDefault(); zoomTo(state.zoom * STEP); }
      else if (ev.key === "-" || ev.key === "−") { ev.preventDefault(); zoomTo(state.zoom / STEP); }
      else if (ev.key === "0") { ev.preventDefault(); zoomTo(fitZoom(), 0, 0); }
    });
    /* Ctrl (or a trackpad's pinch) and the wheel zoom around the pointer; the wheel alone scrolls the page */
    frame.addEventListener("wheel", function (ev) {
      if (!ev.ctrlKey && !ev.metaKey) return;
      ev.preventDefault();
      var r = frame.getBoundingClientRect();
      zoomTo(state.zoom * (ev.deltaY < 0 ? STEP : 1 / STEP), ev.clientX - r.left, ev.clientY - r.top);
    }, { passive: false });
    /* drag to pan; a drag is not a click on what it started on */
    var drag = null, dragged = false;
    frame.addEventListener("pointerdown", function (ev) {
      if (ev.button !== 0 || ev.pointerType === "touch") return;  /* touch scrolls the frame natively */
      drag = { x: ev.clientX, y: ev.clientY, left: frame.scrollLeft, top: frame.scrollTop };
      dragged = false;
    });
    window.addEventListener("pointermove", function (ev) {
      if (!drag) return;
      var dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
      if (!dragged && Math.abs(dx) + Math.abs(dy) < 5) return;
      dragged = true;
      frame.classList.add("panning");
      frame.scrollLeft = drag.left - dx;
      frame.scrollTop = drag.top - dy;
    });
    window.addEventListener("pointerup", function () {
      drag = null;
      frame.classList.remove("panning");
    });
    frame.addEventListener("click", function (ev) {
      if (dragged) { ev.preventDefault(); ev.stopPropagation(); dragged = false; }
    }, true);
    window.addEventListener("resize", function () {
      if (window.innerWidth >= NARROW && state.zoom > fitZoom() && state.fitted) zoomTo(fitZoom(), 0, 0);
    });
    state.fitted = true;
    fromAddress(select);
    window.addEventListener("hashchange", function () { fromAddress(select); });
  }

  var HEALTH = { critical: "critical", watch: "watch", good: "good", uninspected: "never inspected" };

  /* the assets bound to unit uid, under its details */
  function details(uid) {
    var box = document.getElementById("unit-details"), data = document.getElementById("bound-assets");
    if (!box || !data) return;
    var all = JSON.parse(data.textContent || "{}"), items = all[uid] || [];
    var old = box.querySelector("[data-slot='bound-assets']");
    if (old) old.remove();
    var sec = document.createElement("section");
    sec.dataset.slot = "bound-assets";
    sec.innerHTML = "<h3>Bound assets</h3>" + (items.length ? "<ul>" + items.map(function (b) {
      var ratio = b.crack_ratio === null ? "crack unknown" : "crack " + Math.round(100 * b.crack_ratio) + " % of critical";
      var rul = b.rul_q05_cycles === null ? "RUL 5 % beyond reach" : "RUL 5 % " + Math.round(b.rul_q05_cycles).toLocaleString("en-GB") + " cycles";
      return '<li data-health="' + esc(b.health) + '"><a href="/ui/assets/' + encodeURIComponent(b.asset_id) + '">' + esc(b.asset_name) +
        "</a> (" + esc(b.component_id) + "): " + '<span class="health">' + esc(HEALTH[b.health] || b.health) + "</span>, " + ratio + ", " + rul + "</li>";
    }).join("") + "</ul>" : '<p class="muted">No component of an asset is bound to this unit.</p>');
    box.appendChild(sec);
  }

  window.ResonanceSystem = { init: init, details: details, zoom: function () { return state ? state.zoom : 1; }, zoomTo: function (z) { zoomTo(z); } };
})();
