/* Small SVG line/area charts for the operator page (no library). */
"use strict";

window.GcsCharts = (function () {
  const NS = "http://www.w3.org/2000/svg";

  function el(name, attrs, parent) {
    const e = document.createElementNS(NS, name);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }

  function niceTicks(lo, hi, n) {
    if (!(hi > lo)) { hi = lo + 1; }
    const raw = (hi - lo) / n;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map(m => m * mag).find(s => s >= raw) || raw;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(+v.toFixed(10));
    return out;
  }

  /* series: [{x: [], y: [], color, label, fill (bool), dash}] ; opts: {xlabel, ymin, ymax} */
  function draw(svg, series, opts) {
    opts = opts || {};
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    const W = svg.clientWidth || 300, H = svg.clientHeight || 110;
    svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
    const m = {l: 38, r: 6, t: 6, b: 18};
    let xmin = Infinity, xmax = -Infinity, ymin = Infinity, ymax = -Infinity;
    for (const s of series) {
      for (let i = 0; i < s.x.length; i++) {
        const x = s.x[i], y = s.y[i];
        if (x == null || y == null || !isFinite(x) || !isFinite(y)) continue;
        xmin = Math.min(xmin, x); xmax = Math.max(xmax, x);
        ymin = Math.min(ymin, y); ymax = Math.max(ymax, y);
      }
    }
    if (!isFinite(xmin)) { el("text", {x: W / 2, y: H / 2, "text-anchor": "middle", fill: "#444", "font-size": 11}, svg).textContent = "no data"; return; }
    if (opts.ymin != null) ymin = Math.min(ymin, opts.ymin);
    if (opts.ymax != null) ymax = Math.max(ymax, opts.ymax);
    if (ymax - ymin < 1e-9) { ymin -= 1; ymax += 1; }
    const pad = (ymax - ymin) * 0.05; ymin -= pad; ymax += pad;
    const sx = x => m.l + (x - xmin) / ((xmax - xmin) || 1) * (W - m.l - m.r);
    const sy = y => H - m.b - (y - ymin) / (ymax - ymin) * (H - m.t - m.b);
    const axis = el("g", {"font-size": 10, fill: "#333"}, svg);
    for (const v of niceTicks(ymin, ymax, 4)) {
      el("line", {x1: m.l, x2: W - m.r, y1: sy(v), y2: sy(v), stroke: "#e2e2e2"}, axis);
      el("text", {x: m.l - 3, y: sy(v) + 3, "text-anchor": "end"}, axis).textContent = String(+v.toPrecision(4));
    }
    for (const v of niceTicks(xmin, xmax, 6)) {
      el("text", {x: sx(v), y: H - 5, "text-anchor": "middle"}, axis).textContent = String(+v.toPrecision(4));
    }
    if (opts.xlabel) el("text", {x: W - m.r, y: H - 5, "text-anchor": "end"}, axis).textContent = opts.xlabel;
    for (const s of series) {
      let d = "", started = false, first = null, last = null;
      for (let i = 0; i < s.x.length; i++) {
        const x = s.x[i], y = s.y[i];
        if (x == null || y == null || !isFinite(y)) {
          if (s.fill && started) { d += `L${sx(last).toFixed(1)},${sy(ymin).toFixed(1)}`; }
          started = false; continue;
        }
        if (!started) {
          d += s.fill ? `M${sx(x).toFixed(1)},${sy(ymin).toFixed(1)}L${sx(x).toFixed(1)},${sy(y).toFixed(1)}`
                      : `M${sx(x).toFixed(1)},${sy(y).toFixed(1)}`;
          started = true; if (first == null) first = x;
        } else {
          d += `L${sx(x).toFixed(1)},${sy(y).toFixed(1)}`;
        }
        last = x;
      }
      if (s.fill && started) d += `L${sx(last).toFixed(1)},${sy(ymin).toFixed(1)}Z`;
      el("path", {d: d, fill: s.fill ? s.color : "none", "fill-opacity": s.fill ? 0.55 : 0,
                  stroke: s.color, "stroke-width": s.width || 1.5,
                  "stroke-dasharray": s.dash || "none"}, svg);
    }
    const legend = el("g", {"font-size": 10}, svg);
    let lx = m.l + 4;
    for (const s of series) {
      if (!s.label) continue;
      el("rect", {x: lx, y: m.t + 1, width: 10, height: 6, fill: s.color}, legend);
      const t = el("text", {x: lx + 13, y: m.t + 8, fill: "#222"}, legend);
      t.textContent = s.label;
      lx += 18 + 6 * s.label.length;
    }
  }

  return {draw: draw};
})();
