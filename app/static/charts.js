/* Small inline-SVG charts for the Resonance dashboard (no library, no build step).
 * Charts.xy(spec) returns an <svg> string: axes with units, grid, and layers
 * (band, line, step, points, hline, vline, bars), each carrying its data-series attribute.
 * A null among a line's points (or a band's upper and lower points) breaks it in two.
 * Labelled vertical lines put their labels in the top margin, in as many rows as they need
 * not to overlap (the margin grows by a row each).
 * Two charts of one width with the same x.min and x.max share their x axis exactly
 * (the margins are fixed), so one can stand under the other.
 * A chart's legend is a list under the plot (Charts.legend), never drawn over the data. */
(function () {
  "use strict";

  function esc(s) {
    return String(s).replace(/[&<>"']/g, function (c) {
      return { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c];
    });
  }

  function niceStep(span, count) {
    var raw = span / Math.max(1, count);
    var mag = Math.pow(10, Math.floor(Math.log10(raw)));
    var norm = raw / mag;
    var step = norm < 1.5 ? 1 : norm < 3 ? 2 : norm < 7 ? 5 : 10;
    return step * mag;
  }

  function ticks(lo, hi, count) {
    if (!(hi > lo)) { hi = lo + 1; }
    var step = niceStep(hi - lo, count || 5);
    var out = [];
    for (var v = Math.ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return out;
  }

  function fmt(v) {
    var a = Math.abs(v);
    if (a === 0) return "0";
    if (a >= 1e6 || a < 1e-3) return v.toExponential(1).replace("e+", "e");
    if (a >= 1000) return v.toLocaleString("en-GB", { maximumFractionDigits: 0 });
    return String(Math.round(v * 1000) / 1000);
  }

  function extent(values, pad) {
    var lo = Infinity, hi = -Infinity;
    values.forEach(function (v) { if (isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } });
    if (!isFinite(lo)) { lo = 0; hi = 1; }
    if (hi - lo < 1e-12) { var d = Math.abs(lo) * 0.05 || 1; lo -= d; hi += d; }
    var p = (hi - lo) * (pad || 0);
    return [lo - p, hi + p];
  }

  /* the runs of points between nulls */
  function runs(points) {
    var out = [[]];
    points.forEach(function (p) { if (p) out[out.length - 1].push(p); else if (out[out.length - 1].length) out.push([]); });
    return out.filter(function (r) { return r.length; });
  }

  /* spec: {chart, title, width, height, x: {label, min, max}, y: {label, min, max},
   *        layers: [{type, series, points: [[x, y]...] | upper/lower, y, label, cls}], legend: [items]};
   * a vline may set stroke, width, dash ("none" for a solid line), cls, tip and marker (data-marker);
   * an interval is a horizontal bar at y from x0 to x1 (x1 null: to the plot's right edge), with end ticks */
  /* on a narrow screen a chart is drawn narrower (its text stays readable rather than shrinking with it) */
  var NARROW = 640, NARROW_WIDTH = 380;
  function narrow() { return typeof window !== "undefined" && window.innerWidth < NARROW; }

  function xy(spec) {
    var W = Math.min(spec.width || 560, narrow() ? NARROW_WIDTH : Infinity), H = spec.height || 300;
    var m = { l: 68, r: 18, t: 14, b: 46 };
    var xs = [], ys = [];
    spec.layers.forEach(function (L) {
      (L.points || []).forEach(function (p) { if (p) { xs.push(p[0]); ys.push(p[1]); } });
      (L.upper || []).forEach(function (p) { if (p) { xs.push(p[0]); ys.push(p[1]); } });
      (L.lower || []).forEach(function (p) { if (p) { xs.push(p[0]); ys.push(p[1]); } });
      (L.bars || []).forEach(function (b) { xs.push(b[0], b[1]); ys.push(b[2], 0); });
      if (L.type === "step" && L.to !== undefined) xs.push(L.to);
      if (L.type === "hline" && spec.y.includeLines !== false) ys.push(L.y);
      if (L.type === "vline") xs.push(L.x);
      if (L.type === "interval") { xs.push(L.x0); if (L.x1 != null) xs.push(L.x1); ys.push(L.y); }
    });
    var xe = extent(xs, 0.02), ye = extent(ys, 0.06);
    if (spec.x.min !== undefined) xe[0] = spec.x.min;
    if (spec.x.max !== undefined) xe[1] = spec.x.max;
    if (spec.y.min !== undefined) ye[0] = spec.y.min;
    if (spec.y.max !== undefined) ye[1] = spec.y.max;
    var pw = W - m.l - m.r;
    function X(v) { return m.l + (v - xe[0]) / (xe[1] - xe[0]) * pw; }
    /* the vertical lines' labels: right of the line (left of it where they would run past the chart),
     * each in the lowest row of the top margin where it overlaps no other label and no line reaching up
     * to a higher row crosses it (a line whose label is in a higher row reaches up to it); placed from
     * the rightmost line leftwards, so a line's reach passes left of the labels placed before it */
    var placed = [], nrows = 0;
    spec.layers.filter(function (L) { return L.type === "vline" && L.label; })
      .sort(function (a, b) { return b.x - a.x; })
      .forEach(function (L) {
        var w = 6.4 * String(L.label).length, x = X(L.x), right = x + 3 + w > W - 2;
        var span = right ? [x - 3 - w, x - 3] : [x + 3, x + 3 + w];
        function inside(v, sp) { return v > sp[0] - 4 && v < sp[1] + 4; }
        var row = 0;
        while (row < 8 && placed.some(function (p) {
          return (p.row === row && span[0] < p.span[1] + 6 && p.span[0] < span[1] + 6) ||
                 (p.row > row && inside(p.x, span)) || (p.row < row && inside(x, p.span));
        })) row++;
        placed.push({ row: row, span: span, x: x });
        L._row = row;
        L._right = right;
        nrows = Math.max(nrows, row + 1);
      });
    var rows = new Array(nrows);
    m.t += 13 * Math.max(0, rows.length - 1);
    var ph = H - m.t - m.b;
    function Y(v) { return m.t + ph - (v - ye[0]) / (ye[1] - ye[0]) * ph; }
    function pt(p) { return X(p[0]).toFixed(1) + "," + Y(p[1]).toFixed(1); }
    var out = [];
    out.push('<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 ' + W + " " + H + '" role="img" data-chart="' +
             esc(spec.chart) + '" aria-label="' + esc(spec.alt || spec.title || "") + '">');
    out.push("<title>" + esc(spec.alt || spec.title || "") + "</title>");
    out.push('<defs><clipPath id="clip-' + esc(spec.id) + '"><rect x="' + m.l + '" y="' + m.t + '" width="' + pw +
             '" height="' + ph + '"/></clipPath></defs>');
    var xt = ticks(xe[0], xe[1], spec.x.ticks || (W < 560 ? 4 : 6)), yt = ticks(ye[0], ye[1], spec.y.ticks || 5);
    out.push('<g class="grid">');
    xt.forEach(function (v) { out.push('<line x1="' + X(v).toFixed(1) + '" x2="' + X(v).toFixed(1) + '" y1="' + m.t + '" y2="' + (m.t + ph) + '"/>'); });
    yt.forEach(function (v) { out.push('<line x1="' + m.l + '" x2="' + (m.l + pw) + '" y1="' + Y(v).toFixed(1) + '" y2="' + Y(v).toFixed(1) + '"/>'); });
    out.push("</g>");
    out.push('<g clip-path="url(#clip-' + esc(spec.id) + ')">');
    spec.layers.forEach(function (L) {
      var s = ' data-series="' + esc(L.series) + '"';
      if (L.type === "band" && L.upper.length) {
        var ups = runs(L.upper), los = runs(L.lower);
        var d = ups.map(function (u, k) {
          return "M" + u.map(pt).join(" L") + " L" + los[k].slice().reverse().map(pt).join(" L") + " Z";
        }).join(" ");
        out.push('<path' + s + ' d="' + d + '" fill="' + (L.fill || "rgba(31,95,168,0.18)") + '" stroke="none"/>');
      } else if (L.type === "band") {
        out.push('<path' + s + ' d="" fill="none"/>');
      } else if (L.type === "line") {
        var dl = runs(L.points).map(function (r) { return "M" + r.map(pt).join(" L"); }).join(" ");
        out.push('<path' + s + ' d="' + dl + '" fill="none" stroke="' + (L.stroke || "#1f5fa8") + '" stroke-width="' +
                 (L.width || 2) + '"' + (L.dash ? ' stroke-dasharray="' + L.dash + '"' : "") + "/>");
      } else if (L.type === "step") {
        /* a piecewise-constant function: each [x, y] holds from x to the next point's x (the last to L.to) */
        var ds = "";
        L.points.forEach(function (p, i) {
          ds += (i ? " H" + X(p[0]).toFixed(1) + " V" : "M" + X(p[0]).toFixed(1) + ",") + Y(p[1]).toFixed(1);
        });
        if (ds && L.to !== undefined) ds += " H" + X(L.to).toFixed(1);
        out.push('<path' + s + ' d="' + ds + '" fill="none" stroke="' + (L.stroke || "#1f5fa8") + '" stroke-width="' +
                 (L.width || 2) + '"/>');
      } else if (L.type === "vline") {
        var dash = L.dash === "none" ? "" : ' stroke-dasharray="' + esc(L.dash || "3 3") + '"';
        out.push('<line' + s + (L.cls ? ' class="' + esc(L.cls) + '"' : "") + (L.marker ? ' data-marker="' + esc(L.marker) + '"' : "") +
                 ' data-x="' + L.x + '" x1="' + X(L.x).toFixed(1) +
                 '" x2="' + X(L.x).toFixed(1) + '" y1="' + m.t + '" y2="' + (m.t + ph) + '" stroke="' + (L.stroke || "#5b6670") +
                 '" stroke-width="' + (L.width || 1.2) + '"' + dash + "><title>" + esc(L.tip || L.label || fmt(L.x)) + "</title></line>");
      } else if (L.type === "interval") {
        var ix0 = X(L.x0), ix1 = L.x1 == null ? m.l + pw + 4 : X(L.x1), iy = Y(L.y);
        out.push('<path' + s + ' d="M' + ix0.toFixed(1) + "," + (iy - 5).toFixed(1) + " V" + (iy + 5).toFixed(1) + " M" + ix0.toFixed(1) + "," +
                 iy.toFixed(1) + " H" + ix1.toFixed(1) + (L.x1 == null ? "" : " M" + ix1.toFixed(1) + "," + (iy - 5).toFixed(1) + " V" + (iy + 5).toFixed(1)) +
                 '" fill="none" stroke="' + (L.stroke || "#8a4b08") + '" stroke-width="' + (L.width || 3) + '"><title>' + esc(L.tip || "") + "</title></path>");
      } else if (L.type === "points") {
        out.push("<g" + s + ' fill="' + (L.fill || "#111") + '">');
        L.points.forEach(function (p, i) {
          var cls = L.classes && L.classes[i] ? ' class="' + esc(L.classes[i]) + '"' : "";
          out.push('<circle cx="' + X(p[0]).toFixed(1) + '" cy="' + Y(p[1]).toFixed(1) + '" r="' + (L.r || 3) + '"' + cls +
                   "><title>" + esc(L.tip ? L.tip(p, i) : fmt(p[0]) + ", " + fmt(p[1])) + "</title></circle>");
        });
        out.push("</g>");
      } else if (L.type === "hline") {
        out.push('<line' + s + ' x1="' + m.l + '" x2="' + (m.l + pw) + '" y1="' + Y(L.y).toFixed(1) + '" y2="' + Y(L.y).toFixed(1) +
                 '" stroke="' + (L.stroke || "#b3261e") + '" stroke-width="1.6" stroke-dasharray="6 4"/>');
      } else if (L.type === "bars") {
        out.push("<g" + s + ' fill="' + (L.fill || "#5b8fc7") + '">');
        L.bars.forEach(function (b) {
          var x0 = X(b[0]), x1 = X(b[1]), y0 = Y(b[2]), yb = Y(0);
          out.push('<rect x="' + x0.toFixed(1) + '" y="' + y0.toFixed(1) + '" width="' + Math.max(0.5, x1 - x0 - 0.6).toFixed(1) +
                   '" height="' + Math.max(0, yb - y0).toFixed(1) + '"><title>' + esc(fmt(b[0]) + "–" + fmt(b[1]) + ": " + fmt(b[2])) + "</title></rect>");
        });
        out.push("</g>");
      }
    });
    out.push("</g>");
    spec.layers.forEach(function (L) {
      if (L.type === "hline" && L.label) {  /* above the line, or under it when the line is at the top; at its left end with labelAt "left" */
        var left = L.labelAt === "left";
        out.push('<text x="' + (left ? m.l + 4 : m.l + pw - 4) + '" y="' + (Y(L.y) - m.t < 14 ? Y(L.y) + 13 : Y(L.y) - 5).toFixed(1) + '" text-anchor="' +
                 (left ? "start" : "end") + '" fill="' + (L.stroke || "#b3261e") + '">' + esc(L.label) + "</text>");
      }
      if (L.type === "vline" && L.label) {  /* in the top margin, clear of the data; left of the line in the right half */
        var ty = m.t - 3 - 13 * L._row;
        if (L._row) {
          out.push('<line x1="' + X(L.x).toFixed(1) + '" x2="' + X(L.x).toFixed(1) + '" y1="' + m.t + '" y2="' + (ty - 9) +
                   '" stroke="' + (L.stroke || "#5b6670") + '" stroke-width="1"/>');
        }
        out.push('<text data-label-of="' + esc(L.series) + '" x="' + (X(L.x) + (L._right ? -3 : 3)).toFixed(1) + '" y="' +
                 ty + '" text-anchor="' + (L._right ? "end" : "start") + '" fill="' + (L.stroke || "#5b6670") +
                 '">' + esc(L.label) + "</text>");
      }
    });
    out.push('<g class="axis"><path d="M' + m.l + "," + m.t + " V" + (m.t + ph) + " H" + (m.l + pw) + '" fill="none"/>');
    xt.forEach(function (v) {
      out.push('<line x1="' + X(v).toFixed(1) + '" x2="' + X(v).toFixed(1) + '" y1="' + (m.t + ph) + '" y2="' + (m.t + ph + 4) + '"/>' +
               '<text x="' + X(v).toFixed(1) + '" y="' + (m.t + ph + 16) + '" text-anchor="middle">' + esc(fmt(v)) + "</text>");
    });
    yt.forEach(function (v) {
      out.push('<line x1="' + (m.l - 4) + '" x2="' + m.l + '" y1="' + Y(v).toFixed(1) + '" y2="' + Y(v).toFixed(1) + '"/>' +
               '<text x="' + (m.l - 7) + '" y="' + (Y(v) + 4).toFixed(1) + '" text-anchor="end">' + esc(fmt(v)) + "</text>");
    });
    out.push('<text class="axis-label" x="' + (m.l + pw / 2) + '" y="' + (H - 8) + '" text-anchor="middle">' + esc(spec.x.label) + "</text>");
    out.push('<text class="axis-label" transform="translate(15,' + (m.t + ph / 2) + ') rotate(-90)" text-anchor="middle">' + esc(spec.y.label) + "</text>");
    out.push("</g>");
    out.push("</svg>");
    return out.join("") + (spec.legend ? legend(spec.legend) : "");
  }

  /* A chart's legend, under it: each item a small drawing of its mark and its words.
   * item: {kind: "line" | "band" | "point" | "ring" | "vline" | "interval", color, dash, fill, label} */
  function legend(items) {
    return '<ul class="chart-legend">' + items.map(function (item) {
      var c = item.color || "#1f5fa8", dash = item.dash ? ' stroke-dasharray="' + esc(item.dash) + '"' : "", mark;
      if (item.kind === "band") mark = '<rect x="1" y="2" width="20" height="10" fill="' + (item.fill || "rgba(31,95,168,0.25)") + '"/>';
      else if (item.kind === "point") mark = '<circle cx="11" cy="7" r="3.2" fill="' + (item.fill || "#111") + '"/>';
      else if (item.kind === "ring") mark = '<circle cx="11" cy="7" r="4" fill="#fff" stroke="' + c + '" stroke-width="1.8"' + dash + "/>";
      else if (item.kind === "vline") mark = '<line x1="11" x2="11" y1="0" y2="14" stroke="' + c + '" stroke-width="2"' + dash + "/>";
      else if (item.kind === "interval") mark = '<path d="M2,3 V11 M2,7 H20 M20,3 V11" fill="none" stroke="' + c + '" stroke-width="2.4"/>';
      else mark = '<line x1="1" x2="21" y1="7" y2="7" stroke="' + c + '" stroke-width="2"' + dash + "/>";
      return '<li><svg width="22" height="14" viewBox="0 0 22 14" aria-hidden="true" focusable="false">' + mark + "</svg>" + esc(item.label) + "</li>";
    }).join("") + "</ul>";
  }

  /* A table as the text alternative of a chart: headers and rows of numbers. */
  function table(caption, headers, rows) {
    var h = "<details><summary>" + esc(caption) + "</summary><table><thead><tr>" +
      headers.map(function (x) { return "<th>" + esc(x) + "</th>"; }).join("") + "</tr></thead><tbody>";
    rows.forEach(function (r) {
      h += "<tr>" + r.map(function (x) { return '<td class="num">' + esc(typeof x === "number" ? fmt(x) : x) + "</td>"; }).join("") + "</tr>";
    });
    return h + "</tbody></table></details>";
  }

  window.Charts = { xy: xy, table: table, legend: legend, fmt: fmt, esc: esc, ticks: ticks };
})();
