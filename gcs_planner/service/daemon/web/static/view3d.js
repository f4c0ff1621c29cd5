/* 3D view on a 2D canvas (no WebGL): buildings extruded to their heights, the cruise altitude as
   a translucent plane, the route on it, the vehicle and its track.  Painter's algorithm: lower
   parts of the buildings, then the plane and the route, then the parts above the plane. */
"use strict";

window.GcsView3D = (function () {
  function create(canvas, heightColor) {
    const ctx = canvas.getContext("2d");
    const st = {
      buildings: [], cruise: 100, area: null, route: null, seed: null, track: [], vehicle: null,
      waypoints: [], yaw: -0.5, pitch: 0.75, dist: 2200, target: [0, 0, 0], focal: 800,
    };

    function basis() {
      const cp = Math.cos(st.pitch), sp = Math.sin(st.pitch);
      const eye = [st.target[0] + st.dist * cp * Math.sin(st.yaw),
                   st.target[1] - st.dist * cp * Math.cos(st.yaw),
                   st.target[2] + st.dist * sp];
      const f = norm(sub(st.target, eye));
      const r = norm(cross(f, [0, 0, 1]));
      const u = cross(r, f);
      return {eye, f, r, u};
    }
    function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
    function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
    function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
    function norm(a) { const n = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / n, a[1] / n, a[2] / n]; }

    function projector(B, W, H) {
      return function (p) {
        const d = sub(p, B.eye);
        const z = dot(d, B.f);
        if (z < 1) return null;
        return [W / 2 + st.focal * dot(d, B.r) / z, H / 2 - st.focal * dot(d, B.u) / z, z];
      };
    }

    function poly(P, pts, fill, stroke) {
      const q = [];
      for (const p of pts) { const s = P(p); if (!s) return; q.push(s); }
      ctx.beginPath();
      ctx.moveTo(q[0][0], q[0][1]);
      for (let i = 1; i < q.length; i++) ctx.lineTo(q[i][0], q[i][1]);
      ctx.closePath();
      if (fill) { ctx.fillStyle = fill; ctx.fill(); }
      if (stroke) { ctx.strokeStyle = stroke; ctx.stroke(); }
    }

    function line(P, pts, color, width, dash) {
      ctx.beginPath();
      let open = false;
      for (const p of pts) {
        const s = P(p);
        if (!s) { open = false; continue; }
        if (!open) { ctx.moveTo(s[0], s[1]); open = true; } else ctx.lineTo(s[0], s[1]);
      }
      ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
      ctx.stroke(); ctx.setLineDash([]); ctx.lineWidth = 1;
    }

    function shade(rgb, k) {
      return `rgb(${Math.round(rgb[0] * k)},${Math.round(rgb[1] * k)},${Math.round(rgb[2] * k)})`;
    }

    function prism(P, B, b, z0, z1) {
      const rgb = b.rgb;
      const ring = b.ring;
      const walls = [];
      for (let i = 0; i + 1 < ring.length; i++) {
        const a = ring[i], c = ring[i + 1];
        const mid = [(a[0] + c[0]) / 2, (a[1] + c[1]) / 2, (z0 + z1) / 2];
        const nx = c[1] - a[1], ny = -(c[0] - a[0]);
        const light = 0.55 + 0.45 * Math.abs((nx * 0.6 + ny * 0.8) / (Math.hypot(nx, ny) || 1));
        walls.push({d: dot(sub(mid, B.eye), B.f), pts: [[a[0], a[1], z0], [c[0], c[1], z0], [c[0], c[1], z1], [a[0], a[1], z1]], k: light});
      }
      walls.sort((p, q) => q.d - p.d);
      for (const w of walls) poly(P, w.pts, shade(rgb, w.k), b.obstacle ? "#7a0000" : "rgba(0,0,0,0.35)");
      poly(P, ring.map(p => [p[0], p[1], z1]), shade(rgb, 1.0), b.obstacle ? "#c00000" : "rgba(0,0,0,0.4)");
    }

    function render() {
      const W = canvas.clientWidth || 800, H = canvas.clientHeight || 500;
      if (canvas.width !== W || canvas.height !== H) { canvas.width = W; canvas.height = H; }
      st.focal = 0.9 * Math.max(W, H);
      ctx.fillStyle = "#dfe7ef"; ctx.fillRect(0, 0, W, H);
      const B = basis();
      const P = projector(B, W, H);
      if (st.area) poly(P, st.area.map(p => [p[0], p[1], 0]), "#eeeeea", "#888");
      const depth = b => dot(sub([b.cx, b.cy, 0], B.eye), B.f);
      const sorted = st.buildings.slice().sort((p, q) => depth(q) - depth(p));
      for (const b of sorted) prism(P, B, b, 0, Math.min(b.h, st.cruise));
      if (st.area) {
        const xs = st.area.map(p => p[0]), ys = st.area.map(p => p[1]);
        const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
        poly(P, [[x0, y0, st.cruise], [x1, y0, st.cruise], [x1, y1, st.cruise], [x0, y1, st.cruise]],
             "rgba(40,110,220,0.22)", "rgba(40,110,220,0.8)");
      }
      if (st.seed) line(P, st.seed.map(p => [p[0], p[1], st.cruise]), "#ff8c00", 2, [6, 4]);
      if (st.route) line(P, st.route.map(p => [p[0], p[1], st.cruise]), "#e6007e", 3.5);
      for (const w of st.waypoints) {
        const s = P([w[0], w[1], st.cruise]);
        if (s) { ctx.fillStyle = "#000"; ctx.beginPath(); ctx.arc(s[0], s[1], 3, 0, 7); ctx.fill(); }
      }
      for (const b of sorted) if (b.h > st.cruise) prism(P, B, b, st.cruise, b.h);
      if (st.track.length > 1) line(P, st.track, "#0077cc", 2.5);
      if (st.vehicle) {
        const s = P(st.vehicle);
        if (s) { ctx.fillStyle = "#ff6a00"; ctx.strokeStyle = "#000"; ctx.beginPath(); ctx.arc(s[0], s[1], 6, 0, 7); ctx.fill(); ctx.stroke(); }
      }
      ctx.fillStyle = "#222"; ctx.font = "12px sans-serif";
      ctx.fillText(`cruise altitude ${st.cruise.toFixed(0)} m (translucent plane); drag to turn, wheel to zoom`, 8, H - 8);
    }

    let raf = 0;
    // drawn only while visible (the page opens on the 2D map; the tab switch renders)
    function schedule() {
      if (!raf && canvas.offsetParent !== null) raf = requestAnimationFrame(() => { raf = 0; render(); });
    }

    let drag = null;
    canvas.addEventListener("pointerdown", e => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
    canvas.addEventListener("pointerup", () => { drag = null; });
    canvas.addEventListener("pointermove", e => {
      if (!drag) return;
      st.yaw -= (e.clientX - drag[0]) * 0.008;
      st.pitch = Math.min(1.5, Math.max(0.15, st.pitch + (e.clientY - drag[1]) * 0.006));
      drag = [e.clientX, e.clientY]; schedule();
    });
    canvas.addEventListener("wheel", e => {
      e.preventDefault();
      st.dist = Math.min(20000, Math.max(150, st.dist * (e.deltaY > 0 ? 1.12 : 1 / 1.12))); schedule();
    }, {passive: false});
    canvas.addEventListener("keydown", e => {
      const k = e.key;
      if (k === "ArrowLeft") st.yaw += 0.1; else if (k === "ArrowRight") st.yaw -= 0.1;
      else if (k === "ArrowUp") st.pitch = Math.min(1.5, st.pitch + 0.05);
      else if (k === "ArrowDown") st.pitch = Math.max(0.15, st.pitch - 0.05);
      else if (k === "+" || k === "=") st.dist = Math.max(150, st.dist / 1.15);
      else if (k === "-") st.dist = Math.min(20000, st.dist * 1.15);
      else return;
      e.preventDefault(); schedule();
    });

    return {
      state: st,
      render: render,
      schedule: schedule,
      setCity(buildings, area, cruise) {
        st.buildings = buildings.map(b => {
          let cx = 0, cy = 0;
          for (const p of b.ring) { cx += p[0]; cy += p[1]; }
          return Object.assign({}, b, {cx: cx / b.ring.length, cy: cy / b.ring.length, rgb: heightColor(b.h)});
        });
        st.area = area; st.cruise = cruise;
        if (area && area.length) {
          const xs = area.map(p => p[0]), ys = area.map(p => p[1]);
          st.target = [(Math.min(...xs) + Math.max(...xs)) / 2, (Math.min(...ys) + Math.max(...ys)) / 2, 0];
          st.dist = 1.3 * Math.max(Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys));
        }
        schedule();
      },
      setCruise(z) { st.cruise = z; schedule(); },
      setRoute(route, seed, waypoints) { st.route = route; st.seed = seed; st.waypoints = waypoints || []; schedule(); },
      setTrack(track, vehicle) { st.track = track; st.vehicle = vehicle; schedule(); },
    };
  }
  return {create: create};
})();
