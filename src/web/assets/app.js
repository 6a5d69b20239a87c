// The sesc dashboard: speaks the daemon's own protocol (docs/protocol.md) over the WebSocket
// /api/v1/stream and draws what it receives. Hand-written, no library, no build step.
"use strict";

// The Wii Balance Board (board frame, mm: origin at the centre, +x to the subject's right, +y
// forward): its top surface and the rectangle of its four sensors.
const BOARD_OUTLINE_MM = [511, 316];
const SENSOR_SPACING_MM = [433, 238];
const TRAIL_S = 10;
// Each foot is drawn as a rectangle this size (length along the subject's forward direction,
// width), its centre this far behind the skeleton's foot joint (the Kinect's foot joint sits
// over the front of the foot): an outline for the eye, not a measurement.
const FOOT_MM = [240, 95];
const FOOT_CENTRE_BEHIND_JOINT_MM = 40;
const SERIES_S = 30;
// A stream silent for this long is shown as missing rather than frozen.
const STALE_MS = 1500;
const STATE_WORDS = {
  idle: "Idle",
  subject_present: "Subject present",
  calibrating: "Calibrating",
  identified: "Identified",
  tracking: "Tracking",
};
const MODEL_WORDS = {
  sesc: "this subject's own SESC (identified)",
  winter: "literature table (Winter), not this subject's own",
  deleva: "literature table (de Leva), not this subject's own",
};

// What the page has seen: tests read it (window.sescDashboard) to compare with the socket.
const dash = {
  connected: false,
  role: "read_only",
  hello: null,
  state: null,
  lastCom: null,
  lastCop: null,
  comReceivedAt: 0,
  copReceivedAt: 0,
  comPx: null,
  copPx: null,
  dropped: 0,
  messages: 0,
  errors: [],
  // receive-to-paint latency of the CoM (ms) for the last frames drawn
  paintLatencyMs: [],
  trail: [], // {t, com:[x,y]|null, cop:[x,y]|null} by arrival, the daemon's t
  accepted: 0,
  target: null,
  // with the stop rule: the posture count it decides from (the target is then no goal)
  minPostures: null,
  postures: [],
  quality: null,
  report: null,
  // the camera pose from status (p_board = R p_camera + t), and the feet in the board frame (mm)
  camera: null,
  feet: null,
  feetReceivedAt: 0,
  sources: [],
  // the WebSocket's path (with its ticket, never the token)
  streamPath: null,
  // when the state last changed (performance.now(), ms)
  stateSince: 0,
  // how often the page has tried to connect, and why it stopped (a refusal: no retry)
  connectAttempts: 0,
  refused: null,
};
window.sescDashboard = dash;
window.addEventListener("error", (e) => dash.errors.push(String(e.message)));

// What the other views (assess.js) hook onto: every message, every status, the role.
const hooks = { message: [], status: [], role: [] };
const runHooks = (kind, value) => {
  for (const f of hooks[kind]) {
    try {
      f(value);
    } catch (e) {
      dash.errors.push(`${kind} hook: ${e.message}`);
    }
  }
};

// The token: from the address (#token=…) once, then kept for this tab only.
function takeToken() {
  const m = /(?:^#|&)token=([^&]*)/.exec(location.hash);
  if (m) {
    sessionStorage.setItem("sesc-token", decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
  return !!m;
}
takeToken();
const token = () => sessionStorage.getItem("sesc-token");

const $ = (id) => document.getElementById(id);
const fmt = (v, digits = 1) => (v === null || v === undefined || !isFinite(v) ? "–" : v.toFixed(digits));

let ws = null;
let nextId = 1;
const pending = new Map();
let reconnectDelayMs = 500;

// An address the browser fetches by itself (the WebSocket, a report in a frame or a new tab)
// cannot carry the Authorization header, and the token must not appear in an address: the
// daemon gives a single-use ticket for it (POST /api/v1/tickets, the token in the header).
function withTicket(path) {
  const t = token();
  if (!t) return Promise.resolve(path);
  return fetch("/api/v1/tickets", {
    method: "POST",
    headers: { Authorization: `Bearer ${t}`, "Content-Type": "application/json" },
    body: JSON.stringify({ path }),
  }).then((r) =>
    r.json().then((body) => {
      if (!r.ok) throw { ...(body.error || { code: String(r.status), message: r.statusText }), status: r.status };
      return `${path}?ticket=${encodeURIComponent(body.ticket)}`;
    }),
  );
}

function reconnectLater() {
  setTimeout(connect, reconnectDelayMs);
  reconnectDelayMs = Math.min(reconnectDelayMs * 2, 5000);
}

function connect() {
  dash.connectAttempts += 1;
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  withTicket("/api/v1/stream").then(
    (path) => {
      dash.streamPath = path;
      openStream(`${scheme}//${location.host}${path}`);
    },
    (e) => {
      setConnected(false);
      // The daemon answered and refused (a wrong token, 401): asking again gets the same
      // answer, so the page stops and says what to do. Only a failure to reach it (a network
      // error, the daemon restarting, a 5xx) is tried again, ever later.
      if (e && e.status && e.status < 500) {
        dash.refused = e.code || String(e.status);
        $("banner").dataset.state = "refused";
        $("state").textContent = "Not connected";
        $("connection").textContent =
          e.code === "unauthorized"
            ? "the token in this page's address is not the dashboard's: open the address the daemon printed (…/#token=…); not trying again"
            : `the daemon refused the connection (${e.code || e.status}: ${e.message || ""}); not trying again`;
        return;
      }
      dash.refused = null;
      reconnectLater();
    },
  );
}

// A new token in the address (#token=…) after a refusal: try again with it.
window.addEventListener("hashchange", () => {
  if (takeToken() && dash.refused) {
    dash.refused = null;
    reconnectDelayMs = 500;
    connect();
  }
});

function openStream(url) {
  ws = new WebSocket(url);
  ws.onopen = () => {
    reconnectDelayMs = 500;
  };
  ws.onmessage = (e) => {
    let msg;
    try {
      msg = JSON.parse(e.data);
    } catch (err) {
      return;
    }
    dash.messages += 1;
    onMessage(msg);
  };
  ws.onclose = () => {
    setConnected(false);
    for (const [, p] of pending) p.reject(new Error("connection lost"));
    pending.clear();
    reconnectLater();
  };
}

function request(cmd, args = {}) {
  return new Promise((resolve, reject) => {
    if (!ws || ws.readyState !== WebSocket.OPEN) {
      reject(new Error("not connected"));
      return;
    }
    const id = nextId++;
    pending.set(id, { resolve, reject });
    ws.send(JSON.stringify({ id, cmd, ...args }));
  });
}

function setConnected(on) {
  dash.connected = on;
  const c = $("connection");
  c.dataset.connected = String(on);
  c.textContent = on ? `connected to sescd ${dash.hello ? dash.hello.daemon : ""}` : "reconnecting…";
  if (!on) {
    $("banner").dataset.state = "reconnecting";
    $("state").textContent = "Reconnecting…";
  }
}

function onMessage(msg) {
  switch (msg.type) {
    case "hello":
      if (msg.protocol !== "sesc" || msg.version !== 1) {
        $("connection").textContent = `this page speaks sesc protocol 1, the daemon ${msg.protocol} ${msg.version}`;
        ws.close();
        return;
      }
      dash.hello = msg;
      setConnected(true);
      showState({ state: msg.state });
      request("subscribe", { streams: ["com", "cop", "state", "posture", "quality", "raw", "assessment"] }).catch(() => {});
      request("status").then(onStatus).catch(() => {});
      if (token()) {
        request("auth", { token: token() })
          .then((r) => setRole(r.role))
          .catch(() => setRole("read_only"));
      } else {
        setRole("read_only");
      }
      break;
    case "reply": {
      const p = pending.get(msg.id);
      if (p) {
        pending.delete(msg.id);
        if (msg.ok) p.resolve(msg.result);
        else p.reject(Object.assign(new Error(msg.error.message), { code: msg.error.code }));
      }
      break;
    }
    case "com":
      dash.lastCom = msg;
      dash.comReceivedAt = performance.now();
      pushTrail(msg.t, "com", msg.com_board_mm);
      showModel(msg.model, msg.subject);
      changedSinceDraw = true;
      break;
    case "cop":
      dash.lastCop = msg;
      dash.copReceivedAt = performance.now();
      pushTrail(msg.t, "cop", msg.cop_board_mm);
      changedSinceDraw = true;
      break;
    case "state":
      showState(msg);
      break;
    case "posture":
      dash.postures.push(msg);
      dash.accepted = msg.accepted;
      dash.target = msg.target;
      dash.minPostures = msg.min_postures ?? null;
      showCalibration();
      break;
    case "quality":
      dash.quality = msg;
      dash.accepted = msg.accepted;
      dash.target = msg.target;
      dash.minPostures = msg.min_postures ?? null;
      showCalibration();
      break;
    case "raw":
      if (msg.source === "skeleton") onSkeleton(msg.sample.joints || {});
      break;
    case "dropped":
      dash.dropped += msg.count;
      $("dropped").hidden = false;
      $("dropped").textContent = `this page fell behind: ${dash.dropped} messages skipped`;
      break;
    case "bye":
      $("connection").textContent = `the daemon closed the connection: ${msg.reason}`;
      break;
    default:
      break; // newer message types: ignored (protocol versioning)
  }
  runHooks("message", msg);
}

function setRole(role) {
  dash.role = role;
  const control = role === "control";
  $("access").textContent = control
    ? "you may control the daemon"
    : "read-only: open the page with its token (#token=…) to calibrate";
  for (const b of document.querySelectorAll("button[data-cmd], button[data-needs-control]")) b.disabled = !control;
  runHooks("role", role);
}

// The foot joints into the board frame with the camera pose in use (status → camera).
function onSkeleton(joints) {
  const c = dash.camera;
  if (!c || !c.rotation || !c.translation_m) return;
  const toBoardMm = (p) => {
    const R = c.rotation;
    const t = c.translation_m;
    return [0, 1].map((i) => 1000 * (R[i][0] * p[0] + R[i][1] * p[1] + R[i][2] * p[2] + t[i]));
  };
  const R = c.rotation;
  const t = c.translation_m;
  dash.skeleton = {};
  for (const [name, p] of Object.entries(joints)) {
    dash.skeleton[name] = [0, 1, 2].map((i) => R[i][0] * p[0] + R[i][1] * p[1] + R[i][2] * p[2] + t[i]);
  }
  const left = joints.left_foot || joints.left_ankle;
  const right = joints.right_foot || joints.right_ankle;
  if (!left || !right) return;
  dash.feet = { left: toBoardMm(left), right: toBoardMm(right) };
  dash.feetReceivedAt = performance.now();
}

function onStatus(s) {
  runHooks("status", s);
  if (s.camera) dash.camera = s.camera;
  if (Array.isArray(s.sources)) dash.sources = s.sources;
  const m = s.machine || s;
  if (m && m.state) showState({ state: m.state, subject: m.subject, model: m.model });
  if (m && m.postures_accepted !== undefined && m.postures_accepted !== null) {
    dash.accepted = m.postures_accepted;
    showCalibration();
  }
}

function showState(msg) {
  const changed = dash.state !== msg.state;
  if (changed) dash.stateSince = performance.now();
  dash.state = msg.state;
  if (!dash.connected) return;
  if (msg.detail !== undefined) $("state-detail").textContent = msg.detail || "";
  if (changed && (msg.state === "identified" || (msg.state === "tracking" && !dash.report))) {
    const subject = msg.subject || (dash.lastCom && dash.lastCom.subject);
    if (subject) showReport(subject, msg.state === "identified" ? msg.detail : null);
  }
  $("banner").dataset.state = msg.state;
  $("state").textContent = STATE_WORDS[msg.state] || msg.state;
  if (msg.subject !== undefined) $("subject").textContent = msg.subject || "none";
  if (msg.model !== undefined) showModel(msg.model, msg.subject);
  if (msg.state === "calibrating" && dash.postures.length && dash.accepted === 0) {
    dash.postures = [];
  }
}

// The stored profile's quality report (GET /api/v1/subjects/{id}/profile).
function showReport(subject, verdict, attempt = 0) {
  const t = token();
  fetch(`/api/v1/subjects/${encodeURIComponent(subject)}/profile`, {
    headers: t ? { Authorization: `Bearer ${t}` } : {},
  })
    .then((r) => (r.ok ? r.json() : null))
    .then((body) => {
      if (!body || !body.profile) {
        // the store writes the profile off the 15 Hz path, after the state says identified:
        // a page that asks at once may be first; ask again for a while
        const tracked = dash.state === "identified" || dash.state === "tracking";
        if (tracked && !dash.report && attempt < 20) setTimeout(() => showReport(subject, verdict, attempt + 1), 500);
        return;
      }
      const rep = body.profile.report;
      dash.report = rep;
      $("report").hidden = false;
      if (verdict) $("report-verdict").textContent = `The quality gate passed: ${verdict}`;
      else $("report-verdict").textContent = "The profile in use (the gate passed when it was stored).";
      $("report-cond").textContent = fmt(rep.condition_number, 1);
      $("report-rmse").textContent = fmt(rep.residual_rmse_mm, 1);
      $("report-postures").textContent = String(rep.postures.length);
      $("report-date").textContent = body.profile.created_at;
      // the quality report's prediction (absent from profiles of the paper's method)
      const est = rep.estimation || {};
      const predicted = est.predicted_validation_rmse_mm;
      $("report-accuracy").hidden = predicted == null;
      $("report-predicted").textContent = predicted == null ? "–" : fmt(predicted, 1);
      const range = est.predicted_validation_rmse_range_mm;
      $("report-predicted-range").textContent = range
        ? ` (90 % range on a validation of 40 postures: ${fmt(range[0], 1)}–${fmt(range[1], 1)} mm)`
        : "";
      const cells = (p) => [
        [p.name],
        [p.segment],
        [fmt(1000 * p.value_m, 1), true],
        [fmt(1000 * p.std_m, 1), true],
        [p.relative_std_percent === null ? "–" : fmt(p.relative_std_percent, 1), true],
        [p.kappa === null ? "–" : fmt(p.kappa, 3), true],
        [p.t === null ? "–" : fmt(p.t, 1), true],
        [p.p < 0.001 ? "< 0.001" : fmt(p.p, 3), true],
        [[p.poorly_identified ? "poorly identified" : "", p.not_significant ? "not significant" : ""].filter(Boolean).join(", ") || "ok"],
      ];
      // the trunk-orientation terms (wx21 … wy33) correct the tracker, not the body: one line
      const trunk = rep.parameters.filter((p) => TRUNK_TERM.test(p.name));
      const largest = trunk.reduce((a, p) => (a && Math.abs(a.value_m) >= Math.abs(p.value_m) ? a : p), null);
      $("report-trunk-terms").textContent = largest
        ? `${trunk.length} trunk-orientation terms (device corrections), the largest ${largest.name} = ${fmt(1000 * largest.value_m, 1)} mm`
        : "";
      $("report-parameters").tBodies[0].replaceChildren(
        ...rep.parameters.filter((p) => !TRUNK_TERM.test(p.name)).map((p) => {
          const tr = document.createElement("tr");
          for (const [v, num] of cells(p)) {
            const td = document.createElement("td");
            td.textContent = v;
            if (num) td.className = "num";
            tr.append(td);
          }
          return tr;
        })
      );
    })
    .catch(() => {});
}

function showModel(model, subject) {
  $("model").textContent = model ? MODEL_WORDS[model] || model : "none";
  if (subject !== undefined) $("subject").textContent = subject || "none";
}

function pushTrail(t, kind, xy) {
  const last = dash.trail[dash.trail.length - 1];
  if (last && Math.abs(last.t - t) < 1e-6) {
    last[kind] = xy;
  } else {
    dash.trail.push({ t, com: null, cop: null, [kind]: xy });
  }
  const oldest = t - SERIES_S;
  while (dash.trail.length && dash.trail[0].t < oldest) dash.trail.shift();
}

// What the accepted count is measured against, in words: the target with the paper's gate;
// with the stop rule its floor, then the error the fit predicts so far.
function calibrationAim(d) {
  if (d.minPostures === null) return d.target === null ? "–" : String(d.target);
  if (d.accepted < d.minPostures) return `at least ${d.minPostures}`;
  const q = d.quality;
  if (q && q.complete) return "enough: the fit is good";
  const range = q && q.predicted_rmse_range_mm ? ` (90 %: ${fmt(q.predicted_rmse_range_mm[0], 1)}–${fmt(q.predicted_rmse_range_mm[1], 1)})` : "";
  const predicted = q && q.predicted_rmse_mm != null ? `, predicted ${fmt(q.predicted_rmse_mm, 1)} mm${range}` : "";
  return `more until the fit is good${predicted}`;
}

function showCalibration() {
  $("postures-accepted").textContent = String(dash.accepted);
  $("postures-target").textContent = calibrationAim(dash);
  const p = $("postures-progress");
  p.max = dash.minPostures ?? (dash.target || 1);
  p.value = Math.min(dash.accepted, p.max);
  const list = $("posture-list");
  list.replaceChildren(
    ...dash.postures.map((x) => {
      const li = document.createElement("li");
      if (x.pose) li.appendChild(postureThumbnail(x));
      const words = document.createElement("span");
      words.textContent = `posture ${x.index}: mean CoP ${fmt(x.mean_cop_mm[0])}, ${fmt(x.mean_cop_mm[1])} mm, ${fmt(x.mean_load_kg)} kg`;
      li.appendChild(words);
      return li;
    })
  );
  const q = dash.quality;
  if (q) {
    $("condition-number").textContent = q.condition_number === null ? "not yet" : fmt(q.condition_number, 1);
    $("suggestion").textContent = q.suggestion || "";
    $("body-suggestion").textContent = q.suggestion || "";
    $("quality").tBodies[0].replaceChildren(
      ...q.segments.map((s) => {
        const tr = document.createElement("tr");
        for (const [v, num] of [[s.parameter], [s.segment], [fmt(s.excitation, 2), true], [s.kappa === null ? "–" : fmt(s.kappa, 3), true]]) {
          const td = document.createElement("td");
          td.textContent = v;
          if (num) td.className = "num";
          tr.append(td);
        }
        return tr;
      })
    );
  }
}

// ---- drawing ----

function boardTransform(canvas) {
  const margin = 20;
  const scale = Math.min((canvas.width - 2 * margin) / BOARD_OUTLINE_MM[0], (canvas.height - 2 * margin) / BOARD_OUTLINE_MM[1]);
  const cx = canvas.width / 2;
  const cy = canvas.height / 2;
  // +y (forward) up on the screen
  return (xy) => [cx + xy[0] * scale, cy - xy[1] * scale];
}

function drawBoard(now) {
  const canvas = $("board");
  const g = canvas.getContext("2d");
  const px = boardTransform(canvas);
  g.clearRect(0, 0, canvas.width, canvas.height);
  const [ow, oh] = BOARD_OUTLINE_MM;
  const [a, b] = [px([-ow / 2, oh / 2]), px([ow / 2, -oh / 2])];
  g.fillStyle = "#e8e8e8";
  g.strokeStyle = "#555";
  g.lineWidth = 3;
  g.beginPath();
  g.roundRect(a[0], a[1], b[0] - a[0], b[1] - a[1], 18);
  g.fill();
  g.stroke();
  const [sw, sh] = SENSOR_SPACING_MM;
  const [c, d] = [px([-sw / 2, sh / 2]), px([sw / 2, -sh / 2])];
  g.setLineDash([8, 6]);
  g.lineWidth = 1.5;
  g.strokeRect(c[0], c[1], d[0] - c[0], d[1] - c[1]);
  g.setLineDash([]);
  g.fillStyle = "#555";
  for (const s of [[-1, 1], [1, 1], [-1, -1], [1, -1]]) {
    const p = px([(s[0] * sw) / 2, (s[1] * sh) / 2]);
    g.fillRect(p[0] - 5, p[1] - 5, 10, 10);
  }
  g.font = "16px system-ui";
  g.fillText("forward ↑", px([0, oh / 2])[0] - 36, px([0, oh / 2])[1] - 4);

  drawFeet(g, px, now);

  const latest = dash.trail.length ? dash.trail[dash.trail.length - 1].t : 0;
  const comFresh = now - dash.comReceivedAt < STALE_MS;
  const copFresh = now - dash.copReceivedAt < STALE_MS;
  for (const kind of ["cop", "com"]) {
    const colour = kind === "cop" ? "#E69F00" : "#0072B2";
    const fresh = kind === "cop" ? copFresh : comFresh;
    if (!fresh) continue;
    // the fading trail: one path per second of age (10 strokes, not one per segment)
    g.strokeStyle = colour;
    g.lineWidth = 3;
    for (let age = TRAIL_S - 1; age >= 0; age--) {
      const from = latest - age - 1;
      const to = latest - age;
      g.globalAlpha = Math.max(0.05, 1 - (age + 0.5) / TRAIL_S);
      g.beginPath();
      let prev = null;
      for (const s of dash.trail) {
        if (s.t < from - 0.1 || s.t > to || !s[kind]) {
          prev = null;
          continue;
        }
        const p = px(s[kind]);
        if (prev) g.lineTo(p[0], p[1]);
        else g.moveTo(p[0], p[1]);
        prev = p;
      }
      g.stroke();
    }
    g.globalAlpha = 1;
    const last = kind === "cop" ? dash.lastCop && dash.lastCop.cop_board_mm : dash.lastCom && dash.lastCom.com_board_mm;
    if (last) {
      const p = px(last);
      g.fillStyle = colour;
      g.strokeStyle = "#000";
      g.lineWidth = 2;
      g.beginPath();
      if (kind === "cop") g.arc(p[0], p[1], 11, 0, 2 * Math.PI);
      else g.rect(p[0] - 10, p[1] - 10, 20, 20); // a square: told apart by shape too
      g.fill();
      g.stroke();
      dash[kind + "Px"] = p;
    } else {
      dash[kind + "Px"] = null;
    }
  }
}

// The two feet as rectangles facing forward (+y) and the support polygon: the convex hull of
// their corners.
function footCorners(joint) {
  const [l, w] = FOOT_MM;
  const cy = joint[1] - FOOT_CENTRE_BEHIND_JOINT_MM;
  return [
    [joint[0] - w / 2, cy - l / 2],
    [joint[0] + w / 2, cy - l / 2],
    [joint[0] + w / 2, cy + l / 2],
    [joint[0] - w / 2, cy + l / 2],
  ];
}

function convexHull(points) {
  const p = points.slice().sort((a, b) => a[0] - b[0] || a[1] - b[1]);
  const cross = (o, a, b) => (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
  const half = (pts) => {
    const h = [];
    for (const q of pts) {
      while (h.length >= 2 && cross(h[h.length - 2], h[h.length - 1], q) <= 0) h.pop();
      h.push(q);
    }
    h.pop();
    return h;
  };
  return half(p).concat(half(p.slice().reverse()));
}

function drawFeet(g, px, now) {
  if (!dash.feet || now - dash.feetReceivedAt > STALE_MS) {
    dash.supportPolygon = null;
    return;
  }
  const corners = [footCorners(dash.feet.left), footCorners(dash.feet.right)];
  const hull = convexHull(corners.flat());
  dash.supportPolygon = hull;
  g.fillStyle = "rgba(0, 158, 115, 0.15)";
  g.strokeStyle = "#009E73";
  g.lineWidth = 2;
  g.beginPath();
  hull.forEach((q, i) => (i ? g.lineTo(...px(q)) : g.moveTo(...px(q))));
  g.closePath();
  g.fill();
  g.stroke();
  g.fillStyle = "rgba(0, 0, 0, 0.25)";
  for (const foot of corners) {
    g.beginPath();
    foot.forEach((q, i) => (i ? g.lineTo(...px(q)) : g.moveTo(...px(q))));
    g.closePath();
    g.fill();
  }
}

function drawSeries(id, axis, now) {
  const canvas = $(id);
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const latest = dash.trail.length ? dash.trail[dash.trail.length - 1].t : 0;
  const range = axis === 1 ? BOARD_OUTLINE_MM[1] / 2 : BOARD_OUTLINE_MM[0] / 2;
  const x = (t) => canvas.width - ((latest - t) / SERIES_S) * canvas.width;
  const y = (v) => canvas.height / 2 - (v / range) * (canvas.height / 2 - 6);
  g.strokeStyle = "#bbb";
  g.lineWidth = 1;
  g.beginPath();
  g.moveTo(0, y(0));
  g.lineTo(canvas.width, y(0));
  for (let s = 5; s < SERIES_S; s += 5) {
    g.moveTo(x(latest - s), 0);
    g.lineTo(x(latest - s), canvas.height);
  }
  g.stroke();
  g.fillStyle = "#444";
  g.font = "14px system-ui";
  g.fillText(`+${range.toFixed(0)} mm`, 4, 14);
  g.fillText(`−${range.toFixed(0)} mm`, 4, canvas.height - 4);
  for (const kind of ["cop", "com"]) {
    const fresh = now - (kind === "cop" ? dash.copReceivedAt : dash.comReceivedAt) < STALE_MS;
    if (!fresh) continue;
    g.strokeStyle = kind === "cop" ? "#E69F00" : "#0072B2";
    g.lineWidth = kind === "cop" ? 2 : 3;
    g.beginPath();
    let pen = false;
    for (const s of dash.trail) {
      if (!s[kind]) {
        pen = false;
        continue;
      }
      const p = [x(s.t), y(s[kind][axis])];
      if (pen) g.lineTo(p[0], p[1]);
      else g.moveTo(p[0], p[1]);
      pen = true;
    }
    g.stroke();
  }
}

function showNumbers(now) {
  const com = dash.lastCom;
  const cop = dash.lastCop;
  const comFresh = com && now - dash.comReceivedAt < STALE_MS;
  const copFresh = cop && now - dash.copReceivedAt < STALE_MS;
  $("com-x").textContent = comFresh ? fmt(com.com_board_mm[0]) : "–";
  $("com-y").textContent = comFresh ? fmt(com.com_board_mm[1]) : "–";
  $("com-t").textContent = comFresh ? fmt(com.t, 3) : "–";
  const copXY = copFresh ? cop.cop_board_mm : null;
  $("cop-x").textContent = copXY ? fmt(copXY[0]) : "–";
  $("cop-y").textContent = copXY ? fmt(copXY[1]) : "–";
  $("load").textContent = copFresh && cop.load_kg !== null ? fmt(cop.load_kg) : "–";
  $("distance").textContent =
    comFresh && copXY ? fmt(Math.hypot(com.com_board_mm[0] - copXY[0], com.com_board_mm[1] - copXY[1])) : "–";
  $("presence").textContent = presenceWords({
    connected: dash.connected,
    sources: dash.sources,
    state: dash.state,
    copFresh,
    loadKg: cop ? cop.load_kg : null,
    copXY,
    comFresh,
    comSinceState: dash.comReceivedAt >= dash.stateSince && dash.lastCom !== null,
  });
}

// What the banner says is missing, from what the page knows: a source status that says it
// is disconnected is named at once, before its stream goes stale; in tracking, before the
// first CoM since it began (the skeleton comes after the board), the page waits for it, the
// camera being there as far as anyone knows.
function presenceWords(p) {
  const down = (re) => p.sources.some((x) => re.test(x.source) && x.connected === false);
  if (!p.connected) return "";
  if (down(/board/)) return "no board";
  if (down(/kinect|bridge|skeleton|camera/)) return "no camera";
  if (!p.copFresh || p.loadKg === null) return "no board";
  if (!p.copXY) return "nobody on the board";
  if (!p.comFresh) return p.state === "tracking" && !p.comSinceState ? "waiting for the first skeleton" : "no camera";
  return "";
}

// Drawn when a CoM or CoP arrived (at most once per display frame: ~15 frames a second at
// 15 Hz, not the display's 60), and twice a second anyway so that a silent stream turns to
// "missing" on screen.
const IDLE_REDRAW_MS = 500;
let lastDrawnComAt = 0;
let lastDrawnAt = 0;
let changedSinceDraw = true;
function frame() {
  const now = performance.now();
  if (!changedSinceDraw && now - lastDrawnAt < IDLE_REDRAW_MS) {
    requestAnimationFrame(frame);
    return;
  }
  changedSinceDraw = false;
  lastDrawnAt = now;
  drawBoard(now);
  drawSeries("series-ap", 1, now);
  drawSeries("series-ml", 0, now);
  if (!$("view-body").hidden) {
    drawBody("body-front", 0, now);
    drawBody("body-side", 1, now);
  }
  showNumbers(now);
  if (dash.comReceivedAt && dash.comReceivedAt !== lastDrawnComAt) {
    dash.paintLatencyMs.push(now - dash.comReceivedAt);
    if (dash.paintLatencyMs.length > 300) dash.paintLatencyMs.shift();
    lastDrawnComAt = dash.comReceivedAt;
  }
  requestAnimationFrame(frame);
}

// ---- the Calibration view's thumbnails: each accepted posture's mean pose, front view, over
// the board seen from above with its mean CoP ----

// Nominal segment lengths (m) for drawing the pose's directions: an outline, not the subject.
const THUMB_LENGTHS_M = { trunk: 0.5, shoulder: 0.19, hip: 0.09, head: 0.12, upperArm: 0.3, forearm: 0.27, thigh: 0.43, shank: 0.42 };

function postureThumbnail(x) {
  const canvas = document.createElement("canvas");
  canvas.className = "thumbnail";
  canvas.width = 120;
  canvas.height = 225;
  canvas.setAttribute("aria-label", `posture ${x.index}: stick figure and mean CoP`);
  const g = canvas.getContext("2d");
  const p = x.pose;
  const L = THUMB_LENGTHS_M;
  const add = (a, d, k) => [a[0] + d[0] * k, a[1] + d[1] * k, a[2] + d[2] * k];
  const [ax, , az] = p.torso_axes;
  const hip = p.hip_centre_m;
  const neck = add(hip, az, L.trunk);
  const side = { L: -1, R: 1 }; // +x is the subject's right
  const limbs = { upperArmL: 0, upperArmR: 1, forearmL: 2, forearmR: 3, thighL: 4, thighR: 5, shankL: 6, shankR: 7 };
  // front view as you face the subject: their right on your left; 70 px a metre, feet at the
  // figure's bottom edge
  const s = 70;
  const px = (q) => [60 - (q[0] - hip[0]) * s, 140 - q[2] * s];
  const segments = [[hip, neck]];
  for (const k of ["L", "R"]) {
    const shoulder = add(neck, ax, side[k] * L.shoulder);
    const elbow = add(shoulder, p.limb_directions[limbs["upperArm" + k]], L.upperArm);
    const wrist = add(elbow, p.limb_directions[limbs["forearm" + k]], L.forearm);
    const hipJoint = add(hip, ax, side[k] * L.hip);
    const knee = add(hipJoint, p.limb_directions[limbs["thigh" + k]], L.thigh);
    const ankle = add(knee, p.limb_directions[limbs["shank" + k]], L.shank);
    segments.push([neck, shoulder], [shoulder, elbow], [elbow, wrist], [hip, hipJoint], [hipJoint, knee], [knee, ankle]);
  }
  g.strokeStyle = "#111";
  g.lineWidth = 3;
  g.lineCap = "round";
  g.beginPath();
  for (const [a, b] of segments) {
    const [x0, y0] = px(a);
    const [x1, y1] = px(b);
    g.moveTo(x0, y0);
    g.lineTo(x1, y1);
  }
  g.stroke();
  const head = px(add(neck, az, L.head));
  g.beginPath();
  g.arc(head[0], head[1], 7, 0, 2 * Math.PI);
  g.stroke();
  // the board from above (as you face the subject), its mean CoP
  const bw = 110;
  const k = bw / BOARD_OUTLINE_MM[0];
  const bh = BOARD_OUTLINE_MM[1] * k;
  const top = 150;
  g.strokeStyle = "#777";
  g.lineWidth = 1;
  g.strokeRect(5, top, bw, bh);
  const c = x.mean_cop_mm;
  g.fillStyle = getComputedStyle(document.documentElement).getPropertyValue("--cop");
  g.beginPath();
  g.arc(5 + bw / 2 - c[0] * k, top + bh / 2 - c[1] * k, 4, 0, 2 * Math.PI);
  g.fill();
  dash.thumbnailsDrawn = (dash.thumbnailsDrawn || 0) + 1;
  return canvas;
}

// ---- the Body view: the skeleton front and side, limbs coloured by identification ----

const LIMBS = [
  // [from, to, parameter family]
  ["head", "neck", "r1"], ["neck", "torso", "r1"], ["torso", "left_hip", "r1"], ["torso", "right_hip", "r1"],
  ["left_hip", "right_hip", "r1"], ["neck", "left_shoulder", "r1"], ["neck", "right_shoulder", "r1"],
  ["left_shoulder", "left_elbow", "r2L"], ["right_shoulder", "right_elbow", "r2R"],
  ["left_elbow", "left_hand", "r3L"], ["right_elbow", "right_hand", "r3R"],
  ["left_hip", "left_knee", "r6L"], ["right_hip", "right_knee", "r6R"],
  ["left_knee", "left_foot", "r7L"], ["right_knee", "right_foot", "r7R"],
];
// the names of the trunk-orientation terms (docs/spec/sesc-model.md §4.5)
const TRUNK_TERM = /^w[xy][1-3][1-3]$/;
// κ above identification.kappa_flag (10 by default) is flagged "poorly identified"
const KAPPA_IDENTIFIED = 10;
// identification.prior_max_sd_ratio's default
const PRIOR_MAX_SD_RATIO = 0.98;
const EXCITED = 0.2;
const LIMB_COLOURS = { grey: "#999999", amber: "#E69F00", green: "#009E73" };

// The colour of a limb from the quality stream (or, once identified, the stored report): the
// parameters of its family (r2L and r2R are r2 in the reduced model; r1 is r1x, r1y, r1z) and
// the worst of them.
function limbColour(family) {
  const matches = (name) => name === family || name === family.slice(0, 2) || (family === "r1" && name.startsWith("r1"));
  if (dash.state === "tracking" || dash.state === "identified") {
    if (dash.report) {
      const ps = dash.report.parameters.filter((p) => matches(p.name));
      if (ps.length) return ps.some((p) => p.poorly_identified) ? "amber" : "green";
    }
  }
  const q = dash.quality;
  if (!q) return "grey";
  const segs = q.segments.filter((s) => matches(s.parameter));
  if (!segs.length) return "grey";
  // a prior fit (map-robust) says how much the postures taught by the sd ratio, not κ
  const taught = (s) => (s.sd_ratio_to_prior != null ? s.sd_ratio_to_prior <= PRIOR_MAX_SD_RATIO : s.kappa !== null && s.kappa < KAPPA_IDENTIFIED);
  const rank = (s) => (taught(s) ? 2 : s.excitation >= EXCITED ? 1 : 0);
  return ["grey", "amber", "green"][Math.min(...segs.map(rank))];
}

// horizontal: the board axis across the canvas (0: x, seen from the front, so the subject's
// right is on the viewer's left; 1: y, seen from the subject's left, forward to the right)
function drawBody(id, horizontal, now) {
  const canvas = $(id);
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const sk = dash.skeleton;
  if (!sk || now - dash.feetReceivedAt > STALE_MS) {
    g.fillStyle = "#444";
    g.font = "22px system-ui";
    g.fillText("no skeleton", 20, 40);
    dash.bodyColours = null;
    return;
  }
  // board frame, metres: 2.1 m of height in the canvas, feet at the bottom
  const scale = (canvas.height - 30) / 2.1;
  const sign = horizontal === 0 ? -1 : 1;
  const px = (p) => [canvas.width / 2 + sign * p[horizontal] * scale, canvas.height - 15 - p[2] * scale];
  g.strokeStyle = "#bbb";
  g.lineWidth = 2;
  g.beginPath();
  g.moveTo(0, canvas.height - 15);
  g.lineTo(canvas.width, canvas.height - 15);
  g.stroke();
  const colours = {};
  g.lineCap = "round";
  for (const [a, b, family] of LIMBS) {
    const pa = sk[a] || (a.endsWith("_foot") ? sk[a.replace("foot", "ankle")] : null);
    const pb = sk[b] || (b.endsWith("_foot") ? sk[b.replace("foot", "ankle")] : null) || (b.endsWith("_hand") ? sk[b.replace("hand", "wrist")] : null);
    if (!pa || !pb) continue;
    const colour = limbColour(family);
    colours[`${a}-${b}`] = colour;
    g.strokeStyle = LIMB_COLOURS[colour];
    g.lineWidth = 9;
    g.beginPath();
    g.moveTo(...px(pa));
    g.lineTo(...px(pb));
    g.stroke();
  }
  if (sk.head) {
    g.fillStyle = "#555";
    g.beginPath();
    g.arc(...px(sk.head), 14, 0, 2 * Math.PI);
    g.fill();
  }
  dash.bodyColours = colours;
}

// ---- views and buttons ----

for (const tab of document.querySelectorAll(".tab")) {
  tab.addEventListener("click", () => {
    for (const t of document.querySelectorAll(".tab")) t.setAttribute("aria-selected", String(t === tab));
    for (const v of document.querySelectorAll(".view")) v.hidden = v.id !== `view-${tab.dataset.view}`;
  });
}
for (const b of document.querySelectorAll("button[data-cmd]")) {
  b.disabled = true;
  b.addEventListener("click", () => {
    const out = $("command-result");
    out.className = "";
    out.textContent = `${b.dataset.cmd}…`;
    request(b.dataset.cmd)
      .then((r) => {
        out.textContent = `${b.dataset.cmd}: ${JSON.stringify(r)}`;
        if (b.dataset.cmd !== "cancel_calibration") {
          dash.postures = [];
          dash.accepted = 0;
          showCalibration();
        }
      })
      .catch((e) => {
        out.className = "error";
        out.textContent = `${b.dataset.cmd}: ${e.code ? e.code + ": " : ""}${e.message}`;
      });
  });
}

// ---- the Subjects and History views: the store through the REST routes ----

// GET/POST/DELETE on the API with the token; resolves to the JSON body, rejects with the
// server's {code, message}.
function api(path, options = {}) {
  const headers = { Accept: "application/json" };
  const t = token();
  if (t) headers.Authorization = `Bearer ${t}`;
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  return fetch(path, {
    method: options.method || "GET",
    headers,
    body: options.body === undefined ? undefined : JSON.stringify(options.body),
  }).then((r) =>
    r.json().then((body) => {
      if (!r.ok) throw { ...(body.error || { code: String(r.status), message: r.statusText }), status: r.status };
      return body;
    }),
  );
}

function cell(tr, text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}

function button(td, label, onClick, needsControl = true) {
  const b = document.createElement("button");
  b.type = "button";
  b.textContent = label;
  if (needsControl) {
    b.dataset.needsControl = "true";
    b.disabled = dash.role !== "control";
  }
  b.addEventListener("click", onClick);
  td.appendChild(b);
  return b;
}

const day = (rfc3339) => (rfc3339 ? rfc3339.replace("T", " ").slice(0, 16) : "–");

function showResult(id, text, isError) {
  const out = $(id);
  out.className = isError ? "error" : "";
  out.textContent = text;
}

function loadSubjects() {
  return api("/api/v1/subjects")
    .then((r) => {
      dash.subjects = r.subjects;
      const body = document.querySelector("#subject-list tbody");
      body.replaceChildren();
      for (const s of r.subjects) {
        const tr = document.createElement("tr");
        tr.dataset.subject = s.id;
        if (dash.state !== null && $("subject").textContent === s.id) tr.className = "selected";
        cell(tr, s.id);
        cell(tr, fmt(s.height_m, 2), "num");
        cell(tr, fmt(s.mass_kg, 1), "num");
        cell(tr, s.sex || "–");
        cell(tr, day(s.created_at));
        const actions = cell(tr, "");
        button(actions, "Select", () => selectSubject(s.id)).className = "select-subject";
        button(actions, "Identifications", () => loadIdentifications(s.id), false).className = "show-identifications";
        button(actions, "Delete", () => askDelete(s.id)).className = "delete-subject";
        body.appendChild(tr);
      }
      const pick = $("history-subject");
      const chosen = pick.value;
      pick.replaceChildren(new Option("every subject", ""));
      for (const s of r.subjects) pick.appendChild(new Option(s.id, s.id));
      pick.value = r.subjects.some((s) => s.id === chosen) ? chosen : "";
    })
    .catch((e) => showResult("subject-result", `subjects: ${e.code}: ${e.message}`, true));
}

function selectSubject(id) {
  request("select_subject", { subject: id })
    .then(() => {
      showResult("subject-result", `${id} selected`, false);
      $("subject").textContent = id;
      loadSubjects();
    })
    .catch((e) => showResult("subject-result", `select_subject: ${e.code}: ${e.message}`, true));
}

function loadIdentifications(id) {
  api(`/api/v1/subjects/${encodeURIComponent(id)}/identifications`)
    .then((r) => {
      $("identifications").hidden = false;
      $("identifications-subject").textContent = id;
      const body = document.querySelector("#identification-list tbody");
      body.replaceChildren();
      if (!r.identifications.length) {
        const tr = document.createElement("tr");
        cell(tr, "not identified yet").colSpan = 6;
        body.appendChild(tr);
      }
      for (const i of r.identifications) {
        const tr = document.createElement("tr");
        if (i.in_use) tr.className = "selected in-use";
        cell(tr, day(i.created_at));
        cell(tr, String(i.postures), "num");
        cell(tr, fmt(i.condition_number, 1), "num");
        cell(tr, fmt(i.residual_rmse_mm, 1), "num");
        cell(tr, i.model + (i.board_offset ? " + offset" : ""));
        cell(tr, i.in_use ? "✔ in use" : "");
        body.appendChild(tr);
      }
    })
    .catch((e) => showResult("subject-result", `identifications: ${e.code}: ${e.message}`, true));
}

// Deleting is asked twice: the Delete button, then this panel's own button.
function askDelete(id) {
  const sessions = "their sessions, identifications and recordings";
  $("delete-question").textContent = `Delete ${id} and ${sessions}? This cannot be undone.`;
  $("delete-confirm").hidden = false;
  $("delete-confirm").dataset.subject = id;
}
$("delete-no").addEventListener("click", () => {
  $("delete-confirm").hidden = true;
});
$("delete-yes").addEventListener("click", () => {
  const id = $("delete-confirm").dataset.subject;
  $("delete-confirm").hidden = true;
  api(`/api/v1/subjects/${encodeURIComponent(id)}`, { method: "DELETE" })
    .then((r) => {
      showResult(
        "subject-result",
        `${id} deleted: ${r.identifications} identifications, ${r.sessions} sessions, ` +
          `${r.recordings_deleted.length} recordings`,
        false,
      );
      if ($("identifications-subject").textContent === id) $("identifications").hidden = true;
      loadSubjects();
    })
    .catch((e) => showResult("subject-result", `delete_subject: ${e.code}: ${e.message}`, true));
});

$("subject-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const body = { subject: $("new-subject-id").value.trim() };
  const h = $("new-subject-height").value;
  const m = $("new-subject-mass").value;
  const sex = $("new-subject-sex").value;
  if (h !== "") body.height_m = Number(h);
  if (m !== "") body.mass_kg = Number(m);
  if (sex) body.sex = sex;
  api("/api/v1/subjects", { method: "POST", body })
    .then((r) => {
      showResult("subject-result", `${r.subject.id} created`, false);
      $("subject-form").reset();
      loadSubjects();
    })
    .catch((e) => showResult("subject-result", `create_subject: ${e.code}: ${e.message}`, true));
});

function loadSessions() {
  const subject = $("history-subject").value;
  const q = subject ? `?subject=${encodeURIComponent(subject)}` : "";
  return api(`/api/v1/sessions${q}`)
    .then((r) => {
      const body = document.querySelector("#session-list tbody");
      body.replaceChildren();
      // newest first: the therapist looks for today's
      for (const s of r.sessions.slice().reverse()) {
        const tr = document.createElement("tr");
        tr.dataset.session = String(s.id);
        const sum = s.summary || {};
        cell(tr, String(s.id), "num");
        cell(tr, s.subject || "–");
        cell(tr, day(s.started_at));
        cell(tr, fmt(sum.duration_s, 0), "num");
        cell(tr, sum.model || "–");
        let words = "–";
        if (s.in_progress) words = "in progress";
        else if (s.interrupted) words = "interrupted (the daemon stopped)";
        else if (sum.ticks !== undefined) words = `${sum.com_ticks} of ${sum.ticks} ticks with a CoM, CoP path ${fmt(sum.cop_path_mm, 0)} mm`;
        cell(tr, words);
        const actions = cell(tr, "");
        if (s.recording && !s.recording_pruned_at && !s.in_progress) {
          button(actions, "Open", () => openSession(s.id), false).className = "open-session";
        } else if (s.recording_pruned_at) {
          actions.textContent = "recording deleted (retention)";
        }
        body.appendChild(tr);
      }
      dash.sessionsListed = r.sessions.length;
    })
    .catch((e) => showResult("session-view-note", `sessions: ${e.code}: ${e.message}`, true));
}
$("history-subject").addEventListener("change", loadSessions);

function openSession(id) {
  $("session-view").hidden = false;
  $("session-view-id").textContent = String(id);
  showResult("session-view-note", "loading the recording…", false);
  dash.sessionSeries = null;
  api(`/api/v1/sessions/${id}/series`)
    .then((r) => {
      dash.sessionSeries = r;
      const note = r.com_board_mm
        ? `${r.ticks} ticks at 15 Hz (every ${r.every_nth_tick}. drawn); CoM from the subject's own SESC`
        : `${r.ticks} ticks at 15 Hz; ${r.com_why_none}`;
      showResult("session-view-note", note, false);
      drawSessionSeries("session-ap", 1, r);
      drawSessionSeries("session-ml", 0, r);
    })
    .catch((e) => showResult("session-view-note", `session ${id}: ${e.code}: ${e.message}`, true));
  openReport(`/api/v1/sessions/${id}/report`, $("session-report"), $("session-report-newtab"));
  offerDownloads($("session-csv"), $("session-c3d"), `/api/v1/sessions/${id}`);
}

// A report is a page of its own (its own CSP, no script), framed here through a single-use
// ticket; its link opens it again in a new tab with a ticket of its own.
function openReport(path, frame, newTabButton) {
  frame.hidden = false;
  frame.dataset.loaded = "false";
  if (!frame.dataset.watched) {
    frame.dataset.watched = "true";
    frame.addEventListener("load", () => {
      if (frame.getAttribute("src")) frame.dataset.loaded = "true";
    });
  }
  withTicket(path)
    .then((url) => {
      frame.removeAttribute("srcdoc");
      frame.src = url;
    })
    .catch((e) => {
      const why = `the report: ${e.code || ""} ${e.message || e}`;
      frame.srcdoc = why.replace(/[<>&]/g, (c) => ({ "<": "&lt;", ">": "&gt;", "&": "&amp;" })[c]);
    });
  if (newTabButton) offerReportTab(newTabButton, path);
}

// A link the browser opens by itself (middle-click, "open in a new tab", a download): its
// address holds a single-use ticket, never the token. A fresh ticket replaces it after each
// use and before it expires (a minute; a replaced one stays good until then), so the link
// is always one that opens.
const ticketLinks = new WeakMap();
const TICKET_RENEW_MS = 45000;
function ticketLink(a, path) {
  a.hidden = false;
  a.dataset.path = path;
  let link = ticketLinks.get(a);
  if (!link) {
    link = { timer: null };
    ticketLinks.set(a, link);
    const renewSoon = () => setTimeout(() => renew(), 0);
    a.addEventListener("click", renewSoon);
    a.addEventListener("auxclick", renewSoon);
    a.addEventListener("contextmenu", () => setTimeout(() => renew(), 1000));
  }
  const renew = () => {
    clearTimeout(link.timer);
    const asked = a.dataset.path;
    return withTicket(asked).then(
      (url) => {
        if (a.dataset.path !== asked) return;
        a.href = url;
        a.dataset.ready = "true";
        // only while the link is shown
        if (a.isConnected && !a.hidden) link.timer = setTimeout(renew, TICKET_RENEW_MS);
      },
      (e) => {
        a.removeAttribute("href");
        a.dataset.ready = "false";
        a.title = `cannot open: ${e.code || ""} ${e.message || e}`;
      },
    );
  };
  a.dataset.ready = "false";
  a.removeAttribute("href");
  return renew();
}

// The report at `path` in a new tab: a real link (ticket-backed), so a click, a middle-click
// or the context menu's "open in a new tab" all open it.
function offerReportTab(link, path) {
  link.target = "_blank";
  link.rel = "noopener";
  return ticketLink(link, path);
}

// A session's or an assessment's ticks as CSV and C3D (`sesc export`'s writers).
function offerDownloads(csvLink, c3dLink, base) {
  ticketLink(csvLink, `${base}/ticks.csv`);
  ticketLink(c3dLink, `${base}/ticks.c3d`);
}

function drawSessionSeries(id, axis, r) {
  const canvas = $(id);
  const g = canvas.getContext("2d");
  const w = canvas.width;
  const h = canvas.height;
  g.clearRect(0, 0, w, h);
  const t = r.t_s;
  if (!t.length) return;
  const lines = [[r.cop_board_mm, getComputedStyle(document.documentElement).getPropertyValue("--cop")]];
  if (r.com_board_mm) lines.push([r.com_board_mm, getComputedStyle(document.documentElement).getPropertyValue("--com")]);
  let lo = Infinity;
  let hi = -Infinity;
  for (const [v] of lines) for (const p of v) if (p) { lo = Math.min(lo, p[axis]); hi = Math.max(hi, p[axis]); }
  if (!isFinite(lo)) return;
  const pad = Math.max(5, (hi - lo) * 0.1);
  lo -= pad;
  hi += pad;
  const x = (s) => 50 + ((s - t[0]) / Math.max(1e-9, t[t.length - 1] - t[0])) * (w - 60);
  const y = (v) => h - 20 - ((v - lo) / (hi - lo)) * (h - 30);
  g.fillStyle = "#444";
  g.font = "14px system-ui";
  g.fillText(`${hi.toFixed(0)} mm`, 2, 14);
  g.fillText(`${lo.toFixed(0)} mm`, 2, h - 22);
  g.fillText(`${t[0].toFixed(0)} s`, 50, h - 4);
  g.fillText(`${t[t.length - 1].toFixed(0)} s`, w - 60, h - 4);
  g.lineWidth = 2;
  let points = 0;
  for (const [v, colour] of lines) {
    g.strokeStyle = colour;
    g.beginPath();
    let pen = false;
    for (let i = 0; i < t.length; i++) {
      const p = v[i];
      if (!p) { pen = false; continue; }
      if (pen) g.lineTo(x(t[i]), y(p[axis]));
      else g.moveTo(x(t[i]), y(p[axis]));
      pen = true;
      points += 1;
    }
    g.stroke();
  }
  dash.sessionPointsDrawn = (dash.sessionPointsDrawn || 0) + points;
}

// the views that read the store load when shown
for (const tab of document.querySelectorAll(".tab")) {
  tab.addEventListener("click", () => {
    if (tab.dataset.view === "subjects") loadSubjects();
    if (tab.dataset.view === "history") loadSubjects().then(loadSessions);
  });
}

// The camera pose and the sources' health change rarely: status every 2 s.
setInterval(() => {
  if (dash.connected) request("status").then(onStatus).catch(() => {});
}, 2000);

// assess.js (loaded after this file) works through these.
window.sescPage = { request, api, token, fmt, openReport, offerReportTab, offerDownloads, presenceWords, on: (kind, f) => hooks[kind].push(f) };

setConnected(false);
$("state").textContent = "Connecting…";
connect();
requestAnimationFrame(frame);
