// octopus web console: the operator protocol over this page's WebSocket.
// Requests are octopus_client::Request JSON; every message back is an
// octopus_client::Reply (answers in order, plus pushed `state` replies).
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const LEGS = 6;
  const COLORS = ["#58a6ff", "#3fb950", "#d29922", "#f85149", "#bc8cff", "#39c5cf"];
  const PHASES = ["stance", "lift", "forward", "down", "back-off", "wait-raise", "held"];
  const NEEDS_LEASE = new Set(["enable", "disable", "home", "stand", "sit", "walk", "turn", "reset-fault", "calibrate"]);
  const PLOT_S = 10;
  const LOG_MAX = 300;

  // What the page measured, for people and for the browser test.
  const probe = {
    connected: false, authenticated: false, client: null, states: 0,
    forceSamples: 0, lastForceT: null, mode: null, stepsDone: 0,
    estopClickAt: null, estopSeenAt: null, estopLatencyMs: null,
    lastAnswer: null, lastRefusal: null, holdsLease: false, wsUrl: null,
  };
  window.octopusConsole = probe;

  let ws = null;
  let key = null;              // the pre-shared key: in memory only, never in a URL or storage
  let authRequired = false;
  let heartbeatMs = 250;
  const pending = [];          // requests sent, waiting for their replies (answered in order)
  let op = null;               // the leased command in progress
  let lastBeat = 0;
  let lastState = null;
  let lastMode = null;
  const forces = [];           // {t, fy[6]}
  let reconnectTimer = null;

  // ---- the link ------------------------------------------------------------

  function connect() {
    clearTimeout(reconnectTimer);
    const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";
    probe.wsUrl = url;
    ws = new WebSocket(url);
    ws.onopen = () => { setLink(true, "connected"); probe.connected = true; };
    ws.onmessage = (ev) => {
      let r;
      try { r = JSON.parse(ev.data); } catch (e) { log("unreadable message from the daemon", "bad"); return; }
      onReply(r);
    };
    ws.onclose = (ev) => {
      probe.connected = false; probe.authenticated = false; probe.holdsLease = false;
      setLink(false, "disconnected");
      pending.length = 0;
      if (op) { log(op.name + ": the link closed; the daemon stops the robot after its step (deadman)", "bad"); op = null; }
      log("link closed" + (ev.reason ? ": " + ev.reason : "") + "; reconnecting in 2 s", "bad");
      reconnectTimer = setTimeout(connect, 2000);
    };
    ws.onerror = () => {};
  }

  function setLink(up, text) {
    const l = $("link");
    l.textContent = text;
    l.className = "link " + (up ? "up" : "down");
  }

  function send(req, onReply) {
    if (!ws || ws.readyState !== WebSocket.OPEN) {
      showAnswer(req.cmd + " not sent: no link to the daemon", false);
      return false;
    }
    pending.push({ cmd: req.cmd, onReply });
    ws.send(JSON.stringify(req));
    return true;
  }

  function onReply(r) {
    if (r.cmd === "state" && r.ok) { onState(r.data); return; }
    if (r.cmd === "hello") { onHello(r.data); return; }
    if (r.cmd === "close") { showAnswer(r.error ? r.error.message : "closed", false); log("daemon: " + (r.error ? r.error.message : "closing"), "bad"); return; }
    const p = pending.shift();
    if (p && p.onReply) p.onReply(r);
    else if (!r.ok) showRefusal(r);
  }

  function onHello(h) {
    probe.client = h.client;
    heartbeatMs = Math.max(20, (h.lease_timeout_s * 1000) / 4);
    authRequired = h.auth_required;
    log("connected as client " + h.client + (authRequired ? "; key required" : ""));
    if (!authRequired) { probe.authenticated = true; return; }
    if (key) authenticate(); else showLogin(null);
  }

  function showLogin(error) {
    $("login").hidden = false;
    if (error !== null) txt("login-error", error);
    $("key").focus();
  }

  function authenticate() {
    send({ cmd: "auth", token: key }, (r) => {
      if (r.ok) {
        probe.authenticated = true;
        $("login").hidden = true;
        log("key accepted");
      } else {
        key = null;
        probe.authenticated = false;
        showLogin(r.error ? r.error.message : "refused");
      }
    });
  }

  // ---- commands --------------------------------------------------------------

  function showAnswer(text, ok) {
    const a = $("answer");
    a.textContent = text;
    a.className = "answer " + (ok ? "ok" : "refused");
    if (ok) probe.lastAnswer = text; else probe.lastRefusal = text;
    log(text, ok ? "mine" : "refused");
  }

  function showRefusal(r) {
    showAnswer((r.error && r.error.message) || (r.cmd + " refused"), false);
  }

  // A request that needs no lease (stop, estop, reads).
  function plain(req) {
    send(req, (r) => r.ok ? showAnswer(req.cmd + ": accepted", true) : showRefusal(r));
  }

  // A motion command: take the lease, send it, heartbeat while it runs,
  // give the lease back when it is done (as octoctl does).
  function leased(req) {
    if (op) { showAnswer(req.cmd + " not sent: " + op.name + " is still in progress (stop it first)", false); return; }
    send({ cmd: "lease" }, (r) => {
      if (!r.ok) { showRefusal(r); return; }
      lastBeat = performance.now();
      probe.holdsLease = true;
      send(req, (a) => {
        if (!a.ok) { showRefusal(a); release(); return; }
        showAnswer(req.cmd + ": accepted", true);
        op = { name: req.cmd, c0: lastState ? lastState.cycle : 0, seen: false };
      });
    });
  }

  function release() {
    op = null;
    send({ cmd: "release" }, (r) => {
      probe.holdsLease = false;
      if (!r.ok && r.error && r.error.code !== "no_lease") showRefusal(r);
    });
  }

  function inProgress(name, s) {
    if (name === "enable") return ["disabled", "enabling", "settling"].includes(s.mode);
    if (name === "disable") return s.mode !== "disabled";
    if (name === "reset-fault") return false;
    return s.motion !== null && s.motion !== undefined;
  }

  // Called with every state: heartbeat, and the end of the leased command.
  function tendLease(s) {
    if (!op) return;
    const now = performance.now();
    if (now - lastBeat >= heartbeatMs) {
      lastBeat = now;
      send({ cmd: "heartbeat" }, (r) => {
        if (!r.ok) { showRefusal(r); op = null; probe.holdsLease = false; }
      });
    }
    const moving = inProgress(op.name, s);
    op.seen = op.seen || moving;
    const settled = op.seen || s.cycle > op.c0 + 500;
    const failed = op.name !== "disable" && op.name !== "reset-fault" &&
      (s.fault || ["fault", "estop", "halted"].includes(s.mode));
    if (failed) { log(op.name + " ended in mode " + s.mode, "bad"); release(); }
    else if (settled && !moving) { log(op.name + " done (mode " + s.mode + ")", "mine"); release(); }
  }

  function estop() {
    probe.estopClickAt = performance.now();
    probe.estopSeenAt = null;
    probe.estopLatencyMs = null;
    send({ cmd: "estop" }, (r) => r.ok ? showAnswer("estop: accepted; every drive quick-stops", true) : showRefusal(r));
  }

  function num(id) {
    const v = $(id).value.trim();
    return v === "" ? null : Number(v);
  }

  function wire() {
    $("estop").addEventListener("click", estop);
    document.addEventListener("keydown", (e) => {
      if (e.key === "Escape") { e.preventDefault(); estop(); }
    });
    $("cmd-enable").onclick = () => leased({ cmd: "enable" });
    $("cmd-disable").onclick = () => leased({ cmd: "disable" });
    $("cmd-stand").onclick = () => leased({ cmd: "stand" });
    $("cmd-sit").onclick = () => leased({ cmd: "sit" });
    $("cmd-stop").onclick = () => plain({ cmd: "stop" });
    $("cmd-reset").onclick = () => leased({ cmd: "reset-fault" });
    $("walk-form").addEventListener("submit", (e) => {
      e.preventDefault();
      const req = { cmd: "walk", steps: num("walk-steps"), heading_deg: num("walk-heading") || 0 };
      const stride = num("walk-stride");
      if (stride !== null) req.stride_m = stride;
      leased(req);
    });
    $("turn-form").addEventListener("submit", (e) => {
      e.preventDefault();
      leased({ cmd: "turn", angle_deg: num("turn-angle") });
    });
    $("login-form").addEventListener("submit", (e) => {
      e.preventDefault();
      key = $("key").value;
      $("key").value = "";
      authenticate();
    });
    const legs = $("legs");
    for (let i = 0; i < LEGS; i++) {
      const tr = document.createElement("tr");
      tr.innerHTML = "<td>" + (i + 1) + "</td><td></td><td></td><td></td>";
      legs.appendChild(tr);
    }
    const lg = $("force-legend");
    for (let i = 0; i < LEGS; i++) {
      const s = document.createElement("span");
      s.style.setProperty("--c", COLORS[i]);
      s.textContent = "leg " + (i + 1);
      lg.appendChild(s);
    }
    const d = $("drives");
    for (let i = 0; i < 18; i++) d.appendChild(document.createElement("span"));
  }

  // ---- the live state --------------------------------------------------------

  // Writes only what changed: the page redraws as little as it can.
  const txt = (id, text) => { const e = typeof id === "string" ? $(id) : id; text = String(text); if (e.textContent !== text) e.textContent = text; };
  const cls = (e, c) => { if (e.className !== c) e.className = c; };
  const fmt = (x, d = 3) => (x === null || x === undefined || !isFinite(x)) ? "—" : Number(x).toFixed(d);

  function onState(s) {
    probe.states++;
    lastState = s;
    const mode = s.mode;
    const m = $("mode");
    if (mode !== lastMode) {
      if (lastMode !== null) log("mode " + lastMode + " → " + mode, mode === "estop" || mode === "fault" ? "bad" : "");
      lastMode = mode;
    }
    txt(m, mode);
    if (m.dataset.mode !== mode) m.dataset.mode = mode;
    probe.mode = mode;
    if (mode === "estop" && probe.estopClickAt !== null && probe.estopSeenAt === null) {
      probe.estopSeenAt = performance.now();
      probe.estopLatencyMs = probe.estopSeenAt - probe.estopClickAt;
      log("e-stop seen in the state " + probe.estopLatencyMs.toFixed(0) + " ms after the click", "mine");
    }
    const f = $("fault");
    if (f.hidden !== !s.fault) f.hidden = !s.fault;
    txt(f, s.fault ? "fault: " + s.fault : "");
    txt("motion", s.motion || "none");
    txt("gait-halt", s.gait_halt || "—");
    txt("calibration", s.calibration || "—");
    const lease = s.lease || {};
    probe.holdsLease = !!(s.console && s.console.holds_lease);
    txt("lease", lease.holder === null || lease.holder === undefined
      ? "free (links lost: " + lease.links_lost + ")"
      : (probe.holdsLease ? "held by this page" : "held by client " + lease.holder + " (" + (lease.holder_peer || "?") + ")") +
        "; timeout " + lease.timeout_s + " s");
    probe.stepsDone = s.steps_done;
    txt("steps-done", s.steps_done);
    const w = s.walk;
    if (w && w.what === "walk") {
      txt("steps-asked", w.steps_asked);
      const wp = $("walk-progress"), v = Math.min(s.steps_done, w.steps_asked);
      if (wp.max !== w.steps_asked) wp.max = w.steps_asked;
      if (wp.value !== v) wp.value = v;
      txt("distance", w.distance_m === null ? "—" : fmt(w.distance_m, 3) + " m (" + w.distance_source + ")");
    } else if (w) {
      txt("steps-asked", "— (turn " + w.angle_deg + "°)");
    }
    const p = s.body_position_m;
    txt("body-pos", p ? "x " + fmt(p[0]) + ", y " + fmt(p[1]) + ", z " + fmt(p[2]) + " m (simulator truth)" : "— (no ground truth on the real robot)");
    const live = s.live;
    if (live && live.truth) {
      const a = live.truth.body_rpy_deg;
      txt("body-att", "roll " + fmt(a[0], 2) + "°, pitch " + fmt(a[1], 2) + "°, yaw " + fmt(a[2], 2) + "° (simulator truth)");
    } else {
      txt("body-att", "—");
    }
    renderLegs(s);
    for (const smp of s.forces || []) forces.push(smp);
    if ((s.forces || []).length) {
      probe.forceSamples += s.forces.length;
      probe.lastForceT = forces[forces.length - 1].t;
    }
    while (forces.length && forces[0].t < forces[forces.length - 1].t - PLOT_S) forces.shift();
    if (live) renderBus(live);
    scheduleDraw(live);
    renderStats(s.stats);
    for (const e of s.events || []) {
      const leg = e.leg ? "leg " + e.leg + " " : "";
      log("t " + e.t.toFixed(3) + " s: " + leg + e.kind + (e.value ? " " + Number(e.value).toFixed(3) : ""),
        /fault|estop|lost|halt|abort|too_high/.test(e.kind) ? "bad" : "");
    }
    tendLease(s);
  }

  // The canvases are redrawn at most once per animation frame and 10 times a second.
  let drawPending = false, lastDraw = 0, drawLive = null;
  function scheduleDraw(live) {
    drawLive = live;
    if (drawPending) return;
    drawPending = true;
    const wait = Math.max(0, 100 - (performance.now() - lastDraw));
    setTimeout(() => requestAnimationFrame(() => {
      drawPending = false;
      lastDraw = performance.now();
      drawForces();
      if (drawLive) drawTop(drawLive);
      probe.draws = (probe.draws || 0) + 1;
    }), wait);
  }

  function renderLegs(s) {
    const rows = $("legs").rows;
    const live = s.live;
    for (let i = 0; i < LEGS; i++) {
      const c = rows[i].cells;
      const phase = s.legs[i] || "?";
      txt(c[1], phase);
      cls(c[1], phase === "stance" ? "" : "swing");
      let contact = "—";
      if (live) {
        const bits = live.contact[i];
        contact = (bits & 1 ? "touchdown" : "none") + (bits & 2 ? ", obstacle" : "");
        if (live.truth) contact += " (true: " + ["none", "ground", "box top", "box side"][live.truth.contact[i]] + ")";
      }
      txt(c[2], contact);
      cls(c[2], live && (live.contact[i] & 1) ? "contact" : "");
      txt(c[3], fmt(s.force_y_n[i], 0));
    }
  }

  function renderBus(live) {
    txt("drives-summary", live.drives_enabled + " of 18 in operation enabled");
    const cells = $("drives").children;
    for (let i = 0; i < 18 && i < live.drives.length; i++) {
      const st = live.drives[i];
      const title = "axis " + i + " (leg " + (Math.floor(i / 3) + 1) + ", actuator " + (i % 3 + 1) + "): " + st;
      if (cells[i].title !== title) cells[i].title = title;
      cls(cells[i], st === "operation enabled" ? "on" : /fault/.test(st) ? "fault" : /quick stop/.test(st) ? "stop" : "");
    }
  }

  function renderStats(st) {
    if (!st) return;
    txt("cycles", st.cycles);
    txt("overruns", st.overruns);
    const l = st.wake_latency_us;
    txt("latency", "mean " + fmt(l.mean, 1) + " µs, max " + fmt(l.max, 1) + " µs, p99 " + (l.p99_below === null ? "beyond the histogram" : "< " + l.p99_below + " µs"));
    txt("compute", "mean " + fmt(st.compute_us.mean, 1) + " µs, max " + fmt(st.compute_us.max, 1) + " µs");
    txt("dropped", st.telemetry_dropped);
  }

  // The paper's Fig. 17, live: vertical force per foot against time.
  function drawForces() {
    const cv = $("forces");
    const g = cv.getContext("2d");
    const W = cv.width, H = cv.height, L = 44, B = 20;
    g.clearRect(0, 0, W, H);
    if (!forces.length) return;
    const t1 = forces[forces.length - 1].t, t0 = t1 - PLOT_S;
    // Scale from 500 N up to the largest force shown, at most 5 kN.
    let fmax = 500;
    for (const s of forces) for (const v of s.fy) if (isFinite(v)) fmax = Math.max(fmax, v);
    const fmin = -100;
    fmax = Math.min(5000, Math.ceil(fmax / 250) * 250);
    const x = (t) => L + (W - L - 6) * (t - t0) / PLOT_S;
    const y = (f) => (H - B) - (H - B - 6) * (f - fmin) / (fmax - fmin);
    g.strokeStyle = "#2d3540"; g.fillStyle = "#98a2ad"; g.font = "11px sans-serif"; g.lineWidth = 1;
    for (let f = 0; f <= fmax; f += 250) {
      g.beginPath(); g.moveTo(L, y(f)); g.lineTo(W, y(f)); g.stroke();
      g.fillText(f + " N", 2, y(f) + 4);
    }
    for (let t = Math.ceil(t0); t <= t1; t++) {
      g.beginPath(); g.moveTo(x(t), 6); g.lineTo(x(t), H - B); g.stroke();
      g.fillText(t + " s", x(t) - 8, H - 5);
    }
    for (let i = 0; i < LEGS; i++) {
      g.strokeStyle = COLORS[i]; g.lineWidth = 1.6; g.beginPath();
      forces.forEach((s, k) => k ? g.lineTo(x(s.t), y(s.fy[i])) : g.moveTo(x(s.t), y(s.fy[i])));
      g.stroke();
    }
  }

  // Seen from above, body frame: x right, forward (−z) up the canvas.
  function drawTop(live) {
    const cv = $("top");
    const g = cv.getContext("2d");
    const W = cv.width, H = cv.height, S = W / 2.6; // 2.6 m across
    const px = (x) => W / 2 + x * S, py = (z) => H / 2 + z * S;
    g.clearRect(0, 0, W, H);
    g.strokeStyle = "#2d3540"; g.lineWidth = 1;
    for (let m = -1; m <= 1; m += 0.5) {
      g.beginPath(); g.moveTo(px(m), 0); g.lineTo(px(m), H); g.stroke();
      g.beginPath(); g.moveTo(0, py(m)); g.lineTo(W, py(m)); g.stroke();
    }
    g.fillStyle = "#98a2ad"; g.font = "11px sans-serif"; g.fillText("forward ↑  (grid 0.5 m)", 6, 14);
    const feet = live.feet_m.map((f) => [f[0], f[2]]);
    // Support polygon: convex hull of the stance feet.
    const sup = live.support_legs.map((l) => feet[l - 1]);
    const hull = convexHull(sup);
    if (hull.length >= 3) {
      g.fillStyle = "rgba(63,185,80,0.18)"; g.strokeStyle = "#3fb950"; g.lineWidth = 2; g.beginPath();
      hull.forEach((p, k) => k ? g.lineTo(px(p[0]), py(p[1])) : g.moveTo(px(p[0]), py(p[1])));
      g.closePath(); g.fill(); g.stroke();
    }
    // Body outline (hexagon through the hips is not known here: a marker at the origin).
    g.strokeStyle = "#98a2ad"; g.beginPath(); g.arc(px(0), py(0), 6, 0, 2 * Math.PI); g.stroke();
    for (let i = 0; i < LEGS; i++) {
      const [fx, fz] = feet[i];
      const stance = live.support_legs.includes(i + 1);
      g.fillStyle = COLORS[i]; g.strokeStyle = COLORS[i]; g.lineWidth = 2;
      g.beginPath(); g.arc(px(fx), py(fz), 9, 0, 2 * Math.PI);
      stance ? g.fill() : g.stroke();
      g.fillStyle = stance ? "#000" : COLORS[i]; g.font = "bold 11px sans-serif";
      g.fillText(String(i + 1), px(fx) - 3, py(fz) + 4);
    }
    const c = live.com_m;
    g.strokeStyle = "#fff"; g.lineWidth = 2; g.beginPath();
    g.moveTo(px(c[0]) - 7, py(c[2])); g.lineTo(px(c[0]) + 7, py(c[2]));
    g.moveTo(px(c[0]), py(c[2]) - 7); g.lineTo(px(c[0]), py(c[2]) + 7); g.stroke();
    txt("support", "supporting legs: " + (live.support_legs.join(", ") || "none") +
      "; centre of mass (+) x " + fmt(c[0]) + ", z " + fmt(c[2]) + " m; stability margin " +
      (live.support_margin_m === null ? "— (fewer than 3 feet)" : fmt(live.support_margin_m) + " m"));
  }

  function convexHull(pts) {
    const p = pts.slice().sort((a, b) => a[0] - b[0] || a[1] - b[1]);
    if (p.length < 3) return p;
    const cross = (o, a, b) => (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    const lower = [], upper = [];
    for (const q of p) { while (lower.length >= 2 && cross(lower[lower.length - 2], lower[lower.length - 1], q) <= 0) lower.pop(); lower.push(q); }
    for (const q of p.reverse()) { while (upper.length >= 2 && cross(upper[upper.length - 2], upper[upper.length - 1], q) <= 0) upper.pop(); upper.push(q); }
    return lower.slice(0, -1).concat(upper.slice(0, -1));
  }

  function log(text, cls) {
    const ol = $("log");
    const li = document.createElement("li");
    li.textContent = new Date().toISOString().slice(11, 23) + "  " + text;
    if (cls) li.className = cls;
    ol.insertBefore(li, ol.firstChild);
    while (ol.children.length > LOG_MAX) ol.removeChild(ol.lastChild);
  }

  document.addEventListener("DOMContentLoaded", () => { wire(); connect(); });
})();
