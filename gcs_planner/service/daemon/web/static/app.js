/* The operator page of gcs-planner serve: map, planning by hand, files, flight, history, replay.
   Every API call carries the bearer token kept in sessionStorage (never in a URL). */
"use strict";

(function () {
  const TOKEN_KEY = "gcs-planner-token";
  const COLORS = {route: "#e6007e", seed: "#ff8c00", corridor: "#5aa9e6", track: "#0077cc",
                  replay: "#00a0a0", obstacle: "#c00000"};
  const $ = id => document.getElementById(id);
  const app = window.gcsApp = {
    ready: false, config: null, city: null, plan: null, planId: null, layers: {},
    vehicles: {}, vehicleMarkers: {}, tracks: {}, events: [], watchEvents: [], replay: null, firstPaintMs: null,
  };

  /* ------------------------------------------------------------------ auth */
  function token() { return sessionStorage.getItem(TOKEN_KEY); }
  function authHeaders(extra) { return Object.assign({Authorization: "Bearer " + token()}, extra || {}); }

  async function api(path, opts) {
    opts = opts || {};
    const r = await fetch(path, Object.assign({}, opts, {headers: authHeaders(opts.headers)}));
    if (r.status === 401) { showLogin("The token was refused; sign in again."); throw new Error("401"); }
    return r;
  }
  async function apiJson(path, opts) {
    const r = await api(path, opts);
    const body = await r.json().catch(() => ({}));
    if (!r.ok) throw new Error(detailText(body) || `${r.status} ${r.statusText}`);
    return body;
  }
  function detailText(body) {
    const d = body && body.detail;
    if (!d) return "";
    if (typeof d === "string") return d;
    if (Array.isArray(d)) return d.map(e => `${(e.loc || []).slice(1).join(".")}: ${e.msg}`).join("; ");
    return JSON.stringify(d);
  }

  function showLogin(msg) {
    sessionStorage.removeItem(TOKEN_KEY);
    $("app").hidden = true; $("login").hidden = false; $("logout").hidden = true;
    if (msg) $("login-msg").textContent = msg;
    setStatus("signed out");
  }

  async function signIn() {
    const hash = new URLSearchParams(location.hash.slice(1));
    const code = hash.get("code");
    if (code) {
      history.replaceState(null, "", location.pathname + location.search); // drop the code
      const r = await fetch("ui/session", {method: "POST", headers: {"Content-Type": "application/json"},
                                           body: JSON.stringify({code: code})});
      const body = await r.json().catch(() => ({}));
      if (r.ok && body.token) sessionStorage.setItem(TOKEN_KEY, body.token);
      else if (!token()) { showLogin(body.detail || "The one-time link was refused."); return false; }
    }
    if (!token()) { showLogin(); return false; }
    return true;  // a refused token shows the sign-in form on the first API call
  }

  $("login-form").addEventListener("submit", async e => {
    e.preventDefault();
    sessionStorage.setItem(TOKEN_KEY, $("login-token").value.trim());
    $("login-token").value = "";
    if (await signIn()) start();
  });
  $("logout").addEventListener("click", () => showLogin("Signed out."));

  function setStatus(text) { $("status").textContent = text; }

  /* ---------------------------------------------------------------- colours */
  const RAMP = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  function heightRgb(h) {
    const max = (app.city && app.city.max_height_m) || 200;
    if (h == null) return [120, 120, 120];
    const t = Math.max(0, Math.min(1, h / max)) * (RAMP.length - 1);
    const i = Math.min(RAMP.length - 2, Math.floor(t)), f = t - i;
    return RAMP[i].map((c, k) => Math.round(c + f * (RAMP[i + 1][k] - c)));
  }
  const rgbText = c => `rgb(${c[0]},${c[1]},${c[2]})`;

  /* ------------------------------------------------------------- geometry */
  const R_EARTH = 6371008.8;
  function toLocal(lon, lat) {
    const o = app.city.origin;
    const k = Math.PI / 180;
    return [(lon - o.lon_deg) * k * R_EARTH * Math.cos(o.lat_deg * k), (lat - o.lat_deg) * k * R_EARTH];
  }
  function parseLatLon(text) {
    const p = String(text).split(",").map(s => parseFloat(s.trim()));
    if (p.length !== 2 || !p.every(isFinite) || Math.abs(p[0]) > 90 || Math.abs(p[1]) > 180) return null;
    return L.latLng(p[0], p[1]);
  }
  const fmtLL = ll => `${ll.lat.toFixed(6)},${ll.lng.toFixed(6)}`;

  /* ------------------------------------------------------------------ map */
  let map, view3d;
  const endpoints = {start: null, goal: null};

  function endpointIcon(kind) {
    return L.divIcon({className: "", html: `<div class="endpoint-icon ${kind}"></div>`, iconSize: [18, 18], iconAnchor: [9, 9]});
  }

  function setEndpoint(kind, ll, fromInput) {
    if (!endpoints[kind]) {
      endpoints[kind] = L.marker(ll, {draggable: true, icon: endpointIcon(kind), title: kind, alt: kind,
                                      keyboard: true, zIndexOffset: 1000}).addTo(map);
      endpoints[kind].on("dragend", () => setEndpoint(kind, endpoints[kind].getLatLng()));
    } else {
      endpoints[kind].setLatLng(ll);
    }
    if (!fromInput) $(kind).value = fmtLL(ll);
  }

  function buildMap() {
    const c = app.city;
    map = app.map = L.map("map", {zoomSnap: 0.25, maxZoom: 20, minZoom: 3, preferCanvas: true,
                                  attributionControl: true});
    const area = L.geoJSON(c.area, {style: {color: "#444", weight: 1, dashArray: "4 4", fill: false}, interactive: false});
    map.fitBounds(area.getBounds(), {padding: [10, 10]});
    const bm = app.config.basemap;
    if (bm) addBasemap(bm);
    app.layers.buildings = L.geoJSON(c.buildings, {
      style: f => ({color: "#333", weight: 0.5, fillColor: rgbText(heightRgb(f.properties.height_m)), fillOpacity: 0.85}),
      onEachFeature: (f, layer) => layer.bindTooltip(
        `${f.properties.name || "building " + f.properties.index}: ` +
        (f.properties.height_m == null ? "height unknown" : `${f.properties.height_m.toFixed(0)} m`) +
        (f.properties.obstacle ? " (obstacle above the cap)" : ""), {sticky: true}),
    }).addTo(map);
    app.layers.obstacles = L.geoJSON(c.obstacles, {style: {color: COLORS.obstacle, weight: 2.5, fill: false}, interactive: false}).addTo(map);
    area.addTo(map);
    app.layers.corridor = L.layerGroup().addTo(map);
    app.layers.seed = L.polyline([], {color: COLORS.seed, weight: 3, dashArray: "8 6", interactive: false}).addTo(map);
    app.layers.route = L.polyline([], {color: COLORS.route, weight: 4, interactive: false}).addTo(map);
    app.layers.waypoints = L.layerGroup().addTo(map);
    app.layers.replay = L.polyline([], {color: COLORS.replay, weight: 3, interactive: false}).addTo(map);
    app.layers.replayMarker = L.circleMarker([0, 0], {radius: 6, color: "#000", fillColor: COLORS.replay, fillOpacity: 1, interactive: false});
    L.control.scale({metric: true, imperial: true, maxWidth: 160}).addTo(map);
    const LatLon = L.Control.extend({
      onAdd() { const d = L.DomUtil.create("div", "latlon"); d.textContent = "lat, lon"; this._d = d; return d; },
      set(ll) { this._d.textContent = `${ll.lat.toFixed(6)}, ${ll.lng.toFixed(6)}`; },
    });
    const ll = new LatLon({position: "bottomleft"}).addTo(map);
    map.on("mousemove", e => ll.set(e.latlng));
    map.on("click", e => {
      const kind = document.querySelector("input[name=pick]:checked").value;
      setEndpoint(kind, e.latlng);
      if (kind === "start") document.querySelector("input[name=pick][value=goal]").checked = true;
    });
    const lg = $("legend");
    const stops = [0, 0.25, 0.5, 0.75, 1].map(t => rgbText(heightRgb(t * c.max_height_m))).join(",");
    lg.innerHTML = `<div>building height (m)</div><div class="ramp" style="background:linear-gradient(to right,${stops})"></div>` +
      `<div>0 &nbsp;…&nbsp; ${c.max_height_m.toFixed(0)}; red outline: obstacle above ${c.obstacle_cutoff_m.toFixed(0)} m</div>` +
      `<div><span style="color:${COLORS.route}">━</span> route <span style="color:${COLORS.seed}">┅</span> seed <span style="color:${COLORS.replay}">━</span> flown</div>`;
    if (c.start) $("start").placeholder = `${c.start.lat_deg.toFixed(6)},${c.start.lon_deg.toFixed(6)}`;
    if (c.goal) $("goal").placeholder = `${c.goal.lat_deg.toFixed(6)},${c.goal.lon_deg.toFixed(6)}`;
  }

  function addBasemap(bm) {
    if (bm.kind === "url") {
      L.tileLayer(bm.url, {attribution: bm.attribution || "basemap", maxZoom: 20, minZoom: bm.min_zoom}).addTo(map);
      return;
    }
    const Tiles = L.GridLayer.extend({
      createTile(coords, done) {
        const img = document.createElement("img");
        img.alt = "";
        const url = bm.url.replace("{z}", coords.z).replace("{x}", coords.x).replace("{y}", coords.y);
        fetch(url, {headers: authHeaders()}).then(r => r.ok ? r.blob() : null).then(b => {
          if (b) { img.src = URL.createObjectURL(b); img.onload = () => URL.revokeObjectURL(img.src); }
          done(null, img);
        }).catch(() => done(null, img));
        return img;
      },
    });
    new Tiles({minNativeZoom: bm.min_zoom, maxNativeZoom: bm.max_zoom, maxZoom: 20, attribution: bm.attribution || ""}).addTo(map);
  }

  function build3d() {
    const c = app.city;
    const bs = [];
    for (const f of c.buildings.features) {
      const g = f.geometry;
      const polys = g.type === "Polygon" ? [g.coordinates] : g.coordinates;
      const h = f.properties.height_m == null ? c.alt_cap_m : f.properties.height_m;
      for (const p of polys) bs.push({ring: p[0].map(q => toLocal(q[0], q[1])), h: h, obstacle: f.properties.obstacle});
    }
    view3d = app.view3d = GcsView3D.create($("canvas3d"), h => heightRgb(h));
    view3d.setCity(bs, c.area.coordinates[0].map(q => toLocal(q[0], q[1])), c.cruise_alt_m);
  }

  function selectTab(which) {
    const is3d = which === "3d";
    $("tab-2d").setAttribute("aria-selected", String(!is3d));
    $("tab-3d").setAttribute("aria-selected", String(is3d));
    $("view-2d").hidden = is3d; $("view-3d").hidden = !is3d;
    if (is3d) view3d.render(); else map.invalidateSize();
  }
  $("tab-2d").addEventListener("click", () => selectTab("2d"));
  $("tab-3d").addEventListener("click", () => selectTab("3d"));
  app.selectTab = selectTab;

  /* ------------------------------------------------------------- planning */
  function fillSelect(sel, values, labels) {
    sel.innerHTML = "";
    values.forEach((v, i) => { const o = document.createElement("option"); o.value = v; o.textContent = labels ? labels[i] : v; sel.appendChild(o); });
  }

  for (const kind of ["start", "goal"]) {
    $(kind).addEventListener("change", () => {
      const ll = parseLatLon($(kind).value);
      if (!ll) { $("plan-error").textContent = `${kind}: expected "lat,lon" in degrees`; return; }
      $("plan-error").textContent = "";
      setEndpoint(kind, ll, true);
    });
  }

  async function plan() {
    $("plan-error").textContent = "";
    const start = endpoints.start && endpoints.start.getLatLng(), goal = endpoints.goal && endpoints.goal.getLatLng();
    if (!start || !goal) { $("plan-error").textContent = "Set a start and a goal (click the map or type lat,lon)."; return; }
    const options = {};
    const margin = parseFloat($("margin").value);
    if (isFinite(margin) && margin > 0) options.safety_margin = `${margin}m`;
    const prof = $("profile").value;
    if (prof && prof.startsWith("profile:") && app.config.profile_field) options[app.config.profile_field] = prof.slice(8);
    else if (prof && prof.startsWith("kind:")) options.vehicle = prof.slice(5);
    const body = {start: fmtLL(start), goal: fmtLL(goal), method: $("method").value, scenario: $("scenario").value, options: options};
    if (app.config.preset) body.preset = app.config.preset;
    $("plan-btn").disabled = true;
    $("plan-progress").hidden = false; $("plan-bar").value = 0; $("plan-stage").textContent = "queued";
    try {
      const r = await apiJson("v1/plans", {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)});
      app.planId = r.id;
      let view;
      for (;;) {
        view = await apiJson(`v1/plans/${r.id}`);
        const p = view.progress || {};
        if (typeof p.fraction === "number") $("plan-bar").value = p.fraction;
        $("plan-stage").textContent = `${view.state}${p.stage ? ": " + p.stage : ""}${p.message ? " — " + p.message : ""}`;
        if (["done", "failed", "interrupted"].includes(view.state)) break;
        await new Promise(res => setTimeout(res, 250));
      }
      $("plan-bar").value = 1;
      if (view.state !== "done") throw new Error(view.error || `plan ${view.state}`);
      await showPlan(view);
      loadHistory().catch(() => {});
    } catch (e) {
      if (e.message !== "401") $("plan-error").textContent = e.message;
    } finally {
      $("plan-btn").disabled = false;
    }
  }
  $("plan-btn").addEventListener("click", plan);

  async function showPlan(view) {
    app.plan = view; app.planId = view.id;
    const geo = await apiJson(`v1/plans/${view.id}/files/path.geojson`);
    app.pathGeojson = geo;
    const lines = {}, wps = [], corridor = [];
    for (const f of geo.features) {
      const k = f.properties && f.properties.kind;
      if (f.geometry.type === "LineString") lines[k] = f.geometry.coordinates;
      else if (k === "waypoint" || k === "home") wps.push(f);
      else if (k === "corridor") corridor.push(f);
    }
    app.layers.corridor.clearLayers();
    for (const f of corridor) L.geoJSON(f, {style: {color: COLORS.corridor, weight: 0.7, fillOpacity: 0.12}, interactive: false}).addTo(app.layers.corridor);
    const ll = cs => (cs || []).map(p => [p[1], p[0]]);
    app.layers.seed.setLatLngs(ll(lines.seed));
    app.layers.route.setLatLngs(ll(lines.optimal || lines.seed));
    app.layers.waypoints.clearLayers();
    for (const f of wps) {
      const [lon, lat] = f.geometry.coordinates;
      if (f.properties.kind === "home" && !(lat || lon)) continue;
      L.circleMarker([lat, lon], {radius: 4, color: "#000", fillColor: "#fff", fillOpacity: 1, weight: 1.5, interactive: false})
        .bindTooltip(String(f.properties.seq), {permanent: true, direction: "right", className: "wp-label", offset: [4, 0]})
        .addTo(app.layers.waypoints);
    }
    const route = app.layers.route.getLatLngs();
    if (route.length) map.fitBounds(app.layers.route.getBounds(), {padding: [30, 30], maxZoom: 17});
    const cruise = (view.plan && view.plan.cruise_alt_rel_home_m) || app.city.cruise_alt_m;
    view3d.setCruise(cruise);
    view3d.setRoute((lines.optimal || lines.seed || []).map(p => toLocal(p[0], p[1])),
                    lines.optimal && lines.seed ? lines.seed.map(p => toLocal(p[0], p[1])) : null,
                    wps.filter(f => f.properties.kind === "waypoint").map(f => toLocal(f.geometry.coordinates[0], f.geometry.coordinates[1])));
    showSummary(view);
    for (const b of document.querySelectorAll("#downloads button")) b.disabled = !(view.files || []).includes(b.dataset.file);
    updateFlightButtons();
    $("start").value = fmtLL(L.latLng(view.plan.start.lat_deg, view.plan.start.lon_deg));
    $("goal").value = fmtLL(L.latLng(view.plan.goal.lat_deg, view.plan.goal.lon_deg));
    setEndpoint("start", L.latLng(view.plan.start.lat_deg, view.plan.start.lon_deg));
    setEndpoint("goal", L.latLng(view.plan.goal.lat_deg, view.plan.goal.lon_deg));
    await Promise.all([drawTrajectoryCharts(view), drawProfile(view)]);
    app.shownPlanId = view.id;
  }

  function row(dl, k, v) {
    const dt = document.createElement("dt"); dt.textContent = k;
    const dd = document.createElement("dd"); dd.textContent = v;
    dl.appendChild(dt); dl.appendChild(dd);
  }
  const num = (v, d, unit) => v == null || !isFinite(v) ? "—" : `${(+v).toFixed(d)}${unit ? " " + unit : ""}`;

  function showSummary(view) {
    const p = view.plan || {}, o = p.optimal || {}, s = p.seed || {};
    const dl = $("summary"); dl.innerHTML = "";
    row(dl, "plan", `${view.id} (${p.method || "?"}, ${p.scenario || "?"})`);
    row(dl, "status", `${view.status}${view.verified ? ", verified" : ", NOT verified"}`);
    row(dl, "objective", num(p.method === "optimal" ? o.objective_s : s.objective_s, 1, "s"));
    row(dl, "seed objective", num(s.objective_s, 1, "s"));
    row(dl, "lower bound", num(p.lower_bound_s, 1, "s"));
    if (p.corridor_bound_s != null) row(dl, "corridor bound", num(p.corridor_bound_s, 1, "s"));
    if (p.seed_clearance_shortest_s != null) row(dl, "seed-clearance shortest", num(p.seed_clearance_shortest_s, 1, "s"));
    if (p.lower_bound_free_s != null) row(dl, "lower bound (free)", num(p.lower_bound_free_s, 1, "s"));
    if (p.gap_to_lower_bound != null) row(dl, "gap to lower bound", `${(100 * p.gap_to_lower_bound).toFixed(1)} %`);
    row(dl, "min clearance", num(o.min_obstacle_distance_m != null ? o.min_obstacle_distance_m : s.min_obstacle_distance_m, 2, "m"));
    row(dl, "safety margin", num(p.safety_margin_m, 1, "m"));
    row(dl, "verified", o.verified != null ? (o.verified ? "yes" : "no") : (view.verified ? "yes" : "no"));
    const compute = (o.solve_time_s || 0) + (s.query_ms || 0) / 1000;
    row(dl, "compute time", num(compute, 3, "s"));
    row(dl, "mission", `${(p.mission || {}).items || 0} items, ${(p.mission || {}).fence_polygons || 0} fence polygons`);
  }

  async function drawTrajectoryCharts(view) {
    if (!(view.files || []).includes("trajectory.csv")) return;
    const r = await api(`v1/plans/${view.id}/files/trajectory.csv`);
    const lines = (await r.text()).trim().split("\n");
    const head = lines[0].split(",");
    const col = {};
    head.forEach((h, i) => { col[h] = []; });
    for (let i = 1; i < lines.length; i++) {
      const v = lines[i].split(",");
      head.forEach((h, j) => col[h].push(parseFloat(v[j])));
    }
    app.trajectory = col;
    const t = col.t_s, deg = 180 / Math.PI;
    GcsCharts.draw($("chart-speed"), [{x: t, y: col.speed_m_s, color: "#0b5cad", label: "speed"}], {xlabel: "t (s)", ymin: 0});
    GcsCharts.draw($("chart-rate"), [{x: t, y: col.heading_rate_rad_s.map(v => v * deg), color: "#6a3d9a", label: "heading rate"}], {xlabel: "t (s)"});
    GcsCharts.draw($("chart-controls"), [
      {x: t, y: (col.u_heading_accel_rad_s2 || []).map(v => v * deg), color: "#b15928", label: "heading accel."},
      {x: t, y: col.u_accel_m_s2 || [], color: "#1f78b4", label: "accel."}], {xlabel: "t (s)"});
  }

  async function drawProfile(view) {
    const p = await apiJson(`v1/plans/${view.id}/profile`);
    app.profile = p;
    const x = p.distance_m;
    GcsCharts.draw($("chart-profile"), [
      {x: x, y: p.beside_max_m, color: "#c8a26e", label: `beside (±${p.beside_m} m)`, fill: true},
      {x: x, y: p.under_m, color: "#555", label: "under the path", fill: true},
      {x: [x[0], x[x.length - 1]], y: [p.cruise_alt_m, p.cruise_alt_m], color: "#0b5cad", label: `cruise ${p.cruise_alt_m.toFixed(0)} m`, width: 2.5},
    ], {xlabel: "distance (m)", ymin: 0, ymax: p.cruise_alt_m * 1.1});
  }

  /* ---------------------------------------------------------- downloads */
  for (const b of document.querySelectorAll("#downloads button")) {
    b.addEventListener("click", async () => {
      if (!app.planId) return;
      const r = await api(`v1/plans/${app.planId}/files/${b.dataset.file}`);
      if (!r.ok) { $("plan-error").textContent = `download failed: ${r.status}`; return; }
      const url = URL.createObjectURL(await r.blob());
      const a = document.createElement("a");
      a.href = url; a.download = `${app.planId}-${b.dataset.file}`;
      document.body.appendChild(a); a.click(); a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    });
  }

  /* --------------------------------------------------------------- flight */
  function updateFlightButtons() {
    const ok = !!(app.plan && app.plan.verified && $("vehicle").value);
    $("upload-btn").disabled = !ok; $("fly-btn").disabled = !ok;
  }
  $("vehicle").addEventListener("change", updateFlightButtons);

  async function confirmFlight(fly) {
    const sysid = parseInt($("vehicle").value, 10);
    const pf = await apiJson(`v1/plans/${app.planId}/preflight?system_id=${sysid}`);
    const ul = $("confirm-checks"); ul.innerHTML = "";
    const cls = {passed: "ok", warning: "warn", skipped: "skip", failed: "fail"};
    for (const c of pf.checks) {
      const li = document.createElement("li");
      li.className = cls[c.status] || "fail";
      li.textContent = `${c.name} (${c.status}): ${c.message}`;
      ul.appendChild(li);
    }
    $("confirm-title").textContent = `Pre-flight checks: ${fly ? "fly" : "upload"} ${app.planId} to vehicle ${sysid}`;
    $("confirm-msg").textContent = pf.ok ? (fly ? "Upload the mission with its fence, arm and start it?" : "Upload the mission with its fence?")
                                         : "A check failed: fix it before uploading.";
    $("confirm-ok").disabled = !pf.ok;
    $("confirm-ok").textContent = fly ? "Confirm flight" : "Confirm upload";
    const dlg = $("confirm");
    dlg.showModal();
    const answer = await new Promise(res => {
      $("confirm-ok").onclick = () => res(true);
      $("confirm-cancel").onclick = () => res(false);
      dlg.oncancel = () => res(false);
    });
    dlg.close();
    if (!answer) return;
    const up = await apiJson(`v1/plans/${app.planId}/upload`, {method: "POST", headers: {"Content-Type": "application/json"},
      body: JSON.stringify({system_id: sysid, mode: "mission", fence: true, start: fly})});
    app.upload = {id: up.id, fly: fly, sysid: sysid, planId: app.planId};
    app.tracks[sysid] = [];
    $("flight-state").textContent = `upload ${up.id}: ${up.state}`;
    for (;;) {
      const u = await apiJson(`v1/uploads/${up.id}`);
      const pr = u.progress || {};
      const stage = pr.stage === "flight"
        ? ` (item ${pr.current == null ? "?" : pr.current} of ${pr.total}, cross-track max ${num(pr.max_cross_track_m, 1, "m")}, clearance min ${num(pr.min_obstacle_distance_m, 1, "m")})`
        : pr.stage === "offboard" ? ` (offboard ${num(pr.t_s, 1, "s")} of ${num(pr.duration_s, 1, "s")})`
        : pr.stage ? ` (${pr.stage} ${pr.sent || 0}/${pr.total || 0})` : "";
      $("flight-state").textContent = `upload ${u.id}: ${u.state}${stage}${u.error ? " — " + u.error : ""}`;
      if (["done", "failed", "interrupted"].includes(u.state)) { app.upload.state = u.state; loadHistory().catch(() => {}); break; }
      await new Promise(res => setTimeout(res, 250));
    }
  }
  $("upload-btn").addEventListener("click", () => confirmFlight(false).catch(e => { $("flight-state").textContent = e.message; }));
  $("fly-btn").addEventListener("click", () => confirmFlight(true).catch(e => { $("flight-state").textContent = e.message; }));

  function vehicleIcon() { return L.divIcon({className: "", html: '<div class="vehicle-icon"></div>', iconSize: [16, 16], iconAnchor: [8, 8]}); }

  function onVehicles(list) {
    const sel = $("vehicle"), current = sel.value;
    const ids = list.filter(v => v.connected).map(v => String(v.system_id));
    if (ids.join() !== Array.from(sel.options).map(o => o.value).filter(Boolean).join()) {
      fillSelect(sel, ids.length ? ids : [""], ids.length ? list.filter(v => v.connected).map(v => `system ${v.system_id} (${v.autopilot || "?"} ${v.vehicle_type || ""})`) : ["(none connected)"]);
      if (ids.includes(current)) sel.value = current;
      updateFlightButtons();
    }
    for (const v of list) {
      app.vehicles[v.system_id] = v;
      const p = v.position;
      if (!p || p.lat_deg == null) continue;
      const ll = L.latLng(p.lat_deg, p.lon_deg);
      let m = app.vehicleMarkers[v.system_id];
      if (!m) {
        m = app.vehicleMarkers[v.system_id] = L.marker(ll, {icon: vehicleIcon(), title: `vehicle ${v.system_id}`, alt: `vehicle ${v.system_id}`, keyboard: false, interactive: false, zIndexOffset: 2000}).addTo(map);
        app.layers["track" + v.system_id] = L.polyline([], {color: COLORS.track, weight: 2.5, interactive: false}).addTo(map);
      } else m.setLatLng(ll);
      const tr = app.tracks[v.system_id] = app.tracks[v.system_id] || [];
      const last = tr[tr.length - 1];
      if (!last || last[0] !== p.lat_deg || last[1] !== p.lon_deg) tr.push([p.lat_deg, p.lon_deg, p.alt_rel_home_m]);
      if (tr.length > 20000) tr.splice(0, tr.length - 20000);
      app.layers["track" + v.system_id].setLatLngs(tr.map(q => [q[0], q[1]]));
    }
    const sysid = parseInt(sel.value, 10);
    const v = app.vehicles[sysid];
    const dl = $("vehicle-info"); dl.innerHTML = "";
    if (v) {
      row(dl, "mode", `${v.mode || "?"}${v.armed ? ", armed" : ", disarmed"}`);
      const p = v.position;
      row(dl, "position", p ? `${p.lat_deg.toFixed(6)}, ${p.lon_deg.toFixed(6)}, ${num(p.alt_rel_home_m, 1, "m")} rel. home` : "—");
      const ms = v.mission || {};
      row(dl, "mission", ms.total_items ? `item ${ms.current_seq == null ? "?" : ms.current_seq} of ${ms.total_items}` +
          `${ms.last_reached_seq != null ? `, reached ${ms.last_reached_seq}` : ""}${ms.complete ? " — mission complete" : ""}` : "none");
      if (ms.complete) app.missionComplete = sysid;
      const tr = app.tracks[sysid] || [];
      view3d.setTrack(tr.map(q => { const xy = toLocal(q[1], q[0]); return [xy[0], xy[1], q[2] || 0]; }),
                      p ? (() => { const xy = toLocal(p.lon_deg, p.lat_deg); return [xy[0], xy[1], p.alt_rel_home_m || 0]; })() : null);
    }
  }

  function onDaemonEvent(ev) {
    app.events.push(ev);
    if (ev.kind.startsWith("watch.")) {  // the flight watch: shown the moment it happens
      app.watchEvents.push(ev);
      const d = ev.data || {};
      $("watch-state").textContent = `flight watch: ${ev.kind.slice(6).replace(/_/g, " ")} — ${d.message || ""}`;
      $("watch-state").className = ev.kind === "watch.mode_change" ? "" : "warn";
    }
    const li = document.createElement("li");
    const warn = /^(watch|flight|fence|preflight)\.|lost|failed|breach|cross_track|clearance/.test(ev.kind);
    if (warn) li.className = "warn";
    const t = new Date(ev.t_s * 1000).toLocaleTimeString();
    const data = ev.data ? Object.entries(ev.data).filter(([k, v]) => typeof v !== "object").map(([k, v]) => `${k}=${v}`).join(" ") : "";
    li.textContent = `${t} ${ev.kind}${ev.system_id ? " #" + ev.system_id : ""}${ev.plan_id ? " " + ev.plan_id : ""} ${data}`;
    const ol = $("events");
    ol.appendChild(li);
    while (ol.children.length > 200) ol.removeChild(ol.firstChild);
    ol.scrollTop = ol.scrollHeight;
    if (warn) setStatus(`${ev.kind}${ev.system_id ? " (vehicle " + ev.system_id + ")" : ""}`);
  }

  async function stream() {
    let backoff = 500;
    for (;;) {
      try {
        const r = await api("v1/stream");
        if (!r.ok || !r.body) throw new Error(`stream ${r.status}`);
        setStatus("connected");
        backoff = 500;
        const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
        let buf = "";
        for (;;) {
          const {value, done} = await reader.read();
          if (done) break;
          buf += value;
          let i;
          while ((i = buf.indexOf("\n\n")) >= 0) {
            const block = buf.slice(0, i); buf = buf.slice(i + 2);
            let kind = "message", data = "";
            for (const lineText of block.split("\n")) {
              if (lineText.startsWith("event:")) kind = lineText.slice(6).trim();
              else if (lineText.startsWith("data:")) data += lineText.slice(5).trim();
            }
            if (!data) continue;
            const obj = JSON.parse(data);
            if (kind === "vehicles") onVehicles(obj); else if (kind === "daemon") onDaemonEvent(obj);
          }
        }
      } catch (e) {
        if (e.message === "401") return;
      }
      setStatus("reconnecting…");
      await new Promise(res => setTimeout(res, backoff));
      backoff = Math.min(5000, backoff * 2);
    }
  }

  /* -------------------------------------------------------------- history */
  async function loadHistory() {
    const [plans, tlogs, uploads] = await Promise.all([apiJson("v1/plans?limit=200"), apiJson("v1/tlogs"), apiJson("v1/uploads")]);
    const uh = $("history-uploads"); uh.innerHTML = "";
    for (const u of uploads.uploads.slice().reverse().slice(0, 30)) {
      const li = document.createElement("li");
      const flown = u.request && u.request.start;
      li.textContent = `${u.id} ${flown ? "flight" : "upload"} of ${u.plan_id} to #${(u.request || {}).system_id} ${u.state}${u.verified ? " ✓" : ""}`;
      const b = document.createElement("button"); b.type = "button"; b.textContent = "Open";
      b.setAttribute("aria-label", `Open ${flown ? "flight" : "upload"} ${u.id}`);
      b.addEventListener("click", async () => {
        await showPlan(await apiJson(`v1/plans/${u.plan_id}`));
        $("flight-state").textContent = `${u.id}: ${u.state}${u.error ? " — " + u.error : ""}${u.result && u.result.mission ? `, ${u.result.mission.count} mission items verified ${u.result.mission.verified}` : ""}`;
      });
      li.appendChild(b);
      uh.appendChild(li);
    }
    const ul = $("history-plans"); ul.innerHTML = "";
    for (const p of plans.plans.slice().reverse().slice(0, 50)) {
      const li = document.createElement("li");
      li.textContent = `${p.id} ${p.state}${p.verified ? " ✓" : ""} ${new Date(p.created_s * 1000).toLocaleTimeString()}`;
      if (p.state === "done") {
        const b = document.createElement("button"); b.type = "button"; b.textContent = "Open";
        b.setAttribute("aria-label", `Open plan ${p.id}`);
        b.addEventListener("click", async () => showPlan(await apiJson(`v1/plans/${p.id}`)));
        li.appendChild(b);
      }
      ul.appendChild(li);
    }
    const tl = $("history-tlogs"); tl.innerHTML = "";
    for (const t of tlogs.tlogs.slice().reverse().slice(0, 30)) {
      const li = document.createElement("li");
      li.textContent = `${t.name} (${(t.size_bytes / 1024).toFixed(0)} KiB)`;
      const b = document.createElement("button"); b.type = "button"; b.textContent = "Replay";
      b.setAttribute("aria-label", `Replay ${t.name}`);
      b.addEventListener("click", async () => {
        const q = app.planId ? `?plan_id=${encodeURIComponent(app.planId)}` : "";
        showReplay(await apiJson(`v1/tlogs/${encodeURIComponent(t.name)}/replay${q}`));
      });
      li.appendChild(b);
      tl.appendChild(li);
    }
  }
  $("history-btn").addEventListener("click", () => loadHistory().catch(e => setStatus(e.message)));

  /* --------------------------------------------------------------- replay */
  async function replayFile(file) {
    setStatus(`reading ${file.name}…`);
    const q = new URLSearchParams({name: file.name});
    if (app.planId) q.set("plan_id", app.planId);
    try {
      const r = await apiJson(`v1/replay?${q}`, {method: "POST", headers: {"Content-Type": "application/octet-stream"}, body: file});
      showReplay(r);
      setStatus(`replayed ${file.name}`);
    } catch (e) {
      setStatus(`replay failed: ${e.message}`);
      const dl = $("replay-summary"); dl.innerHTML = ""; row(dl, "error", e.message);
    }
  }
  $("tlog-file").addEventListener("change", e => { if (e.target.files[0]) replayFile(e.target.files[0]); });
  document.addEventListener("dragover", e => { e.preventDefault(); document.body.classList.add("dragging"); });
  document.addEventListener("dragleave", () => document.body.classList.remove("dragging"));
  document.addEventListener("drop", e => {
    e.preventDefault(); document.body.classList.remove("dragging");
    const f = e.dataTransfer && e.dataTransfer.files[0];
    if (f) replayFile(f);
  });

  function showReplay(r) {
    app.replay = r;
    const dl = $("replay-summary"); dl.innerHTML = "";
    row(dl, "log", `${r.log} (${r.format}, ${num(r.duration_s, 1, "s")})`);
    const tr = r.track;
    row(dl, "track", tr ? `${tr.t_s.length} samples, system ${tr.system}` : "no position track");
    const c = r.conformance;
    if (c) {
      for (const [k, v] of Object.entries(c)) if (typeof v === "number" || typeof v === "boolean") row(dl, k.replace(/_/g, " "), typeof v === "number" ? num(v, 2) : String(v));
    }
    const lls = tr ? tr.lat_deg.map((lat, i) => [lat, tr.lon_deg[i]]).filter(p => p[0] != null && p[1] != null && (p[0] || p[1])) : [];
    app.layers.replay.setLatLngs(lls);
    if (lls.length) {
      map.fitBounds(app.layers.replay.getBounds(), {padding: [30, 30], maxZoom: 17});
      $("replay-time").hidden = false;
      const slider = $("replay-slider");
      slider.max = String(lls.length - 1); slider.value = "0";
      app.layers.replayMarker.setLatLng(lls[0]).addTo(map);
      slider.oninput = () => {
        const i = parseInt(slider.value, 10);
        app.layers.replayMarker.setLatLng(lls[i]);
        $("replay-t").textContent = `t = ${tr.t_s[i].toFixed(1)} s`;
      };
      slider.oninput();
    }
  }

  /* ---------------------------------------------------------------- start */
  async function start() {
    const t0 = performance.now();
    $("login").hidden = true; $("app").hidden = false; $("logout").hidden = false;
    setStatus("loading the map…");
    const [config, city] = await Promise.all([apiJson("v1/ui/config"), apiJson("v1/map")]);
    app.config = config; app.city = city;
    $("city").textContent = `${city.name || "map"} — ${city.buildings.features.length} buildings, cap ${city.alt_cap_m.toFixed(0)} m`;
    const profiles = config.profiles.map(p => "profile:" + p.name).concat(config.vehicles.map(v => "kind:" + v));
    fillSelect($("profile"), profiles, config.profiles.map(p => p.name).concat(config.vehicles.map(v => `${v} (default limits)`)));
    fillSelect($("scenario"), config.scenarios);
    fillSelect($("method"), config.methods);
    $("margin").value = String(config.defaults.safety_margin_m);
    if (!map) { buildMap(); build3d(); } else map.invalidateSize();
    await new Promise(res => requestAnimationFrame(() => requestAnimationFrame(res)));
    app.firstPaintMs = performance.now();  // since the navigation started: map drawn
    app.startMs = performance.now() - t0;  // of which: after sign-in
    app.ready = true;
    setStatus("ready");
    stream();
    loadHistory().catch(() => {});
  }

  window.addEventListener("resize", () => { if (view3d && !$("view-3d").hidden) view3d.render(); });
  signIn().then(ok => { if (ok) return start(); }).catch(e => setStatus(`error: ${e.message}`));
})();
