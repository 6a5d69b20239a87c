// The Assessments view and the subject's past assessments (docs/assessments.md): the guided
// assessments' commands (assess_start, assess_confirm, assess_cancel) over the page's
// WebSocket, the `assessment` stream's prompts, phases and result, and the store's list
// (GET /api/v1/subjects/{id}/assessments). Hand-written, no library; app.js's sescPage gives
// the socket, the REST helper and its hooks.
"use strict";

(function assessments() {
  const page = window.sescPage;
  const dash = window.sescDashboard;
  const $ = (id) => document.getElementById(id);
  const fmt = page.fmt;

  const KIND_WORDS = {
    quiet_standing: "Quiet standing, eyes open and closed",
    mctsib: "mCTSIB (firm and foam, eyes open and closed)",
    limits_of_stability: "Limits of stability (8 directions)",
    weight_bearing: "Weight-bearing symmetry",
  };
  const PHASE_WORDS = {
    awaiting_confirm: "waiting for the therapist to confirm",
    settling: "getting ready (not measured yet)",
    measuring: "measuring",
    finished: "finished",
    cancelled: "cancelled",
  };
  // The measures the result and the history show first, per kind (as `sesc assessments`).
  const KEY_MEASURES = {
    quiet_standing: [
      "eo_firm.cop.mean_velocity_ML_AND_AP",
      "ec_firm.cop.mean_velocity_ML_AND_AP",
      "romberg.firm.cop.mean_velocity_ML_AND_AP",
      "eo_firm.cop.rms_AP",
      "ec_firm.cop.rms_AP",
    ],
    mctsib: [
      "eo_firm.cop.rms_AP",
      "ec_foam.cop.rms_AP",
      "romberg.firm.cop.mean_velocity_ML_AND_AP",
      "romberg.foam.cop.mean_velocity_ML_AND_AP",
      "ec_foam.cop.mean_velocity_ML_AND_AP",
    ],
    limits_of_stability: [
      "los.area_mm2",
      "los.mean_excursion_pct_support",
      "los.mean_directional_control_pct",
      "lean_forward.excursion_mm",
      "lean_backward.excursion_mm",
      "lean_left.excursion_mm",
      "lean_right.excursion_mm",
    ],
    weight_bearing: ["right_share_pct", "left_share_pct", "asymmetry_pct", "share_sd_pct"],
  };
  // Clockwise from forward, as src/assessment/kinds.rs's Direction::ALL.
  const DIRECTIONS = ["forward", "forward_right", "right", "backward_right", "backward", "backward_left", "left", "forward_left"];
  const unit = (i) => [Math.sin((i * Math.PI) / 4), Math.cos((i * Math.PI) / 4)];
  // The live plot's half-width, mm: a lean of an adult reaches 80–150 mm.
  const LOS_RANGE_MM = 200;

  // What the view has seen: tests read it (window.sescDashboard.assess).
  const assess = {
    kinds: null,
    running: null, // the progress (assess_status's) or null
    phase: null,
    phaseEndT: null,
    phaseLengthS: null,
    prompts: [], // {audience, text} in order
    subjectPrompt: "",
    therapistPrompt: "",
    refusal: null,
    result: null,
    resultId: null,
    reportUrl: null,
    cancelled: null,
    // limits of stability: the reference stance and the furthest point per direction (mm)
    reference: null,
    reached: new Array(8).fill(null),
    history: null,
  };
  dash.assess = assess;

  // ---- the kinds and their defaults, from the daemon ----
  function loadKinds() {
    return page
      .api("/api/v1/assessments/kinds")
      .then((r) => {
        assess.kinds = r;
        const pick = $("assess-kind");
        const chosen = pick.value;
        pick.replaceChildren(...r.kinds.map((k) => new Option(KIND_WORDS[k.kind] || k.kind, k.kind)));
        if (chosen) pick.value = chosen;
        $("assess-trial-s").min = r.trial_s.min;
        $("assess-trial-s").max = r.trial_s.max;
        $("assess-settle-s").min = r.settle_s.min;
        $("assess-settle-s").max = r.settle_s.max;
        showDefaults();
      })
      .catch((e) => say(`assessment kinds: ${e.code}: ${e.message}`, true));
  }

  function kindInfo(kind) {
    return assess.kinds && assess.kinds.kinds.find((k) => k.kind === kind);
  }

  function showDefaults() {
    const k = kindInfo($("assess-kind").value);
    if (!k) return;
    $("assess-trial-s").placeholder = String(k.default_trial_s);
    $("assess-settle-s").placeholder = String(k.default_settle_s);
    $("assess-defaults").textContent =
      `the daemon's defaults: ${k.default_trial_s} s measured per trial after ${k.default_settle_s} s to follow ` +
      `the prompt; ${k.trials.length} trial${k.trials.length > 1 ? "s" : ""} (${k.trials.join(", ")})` +
      (k.needs_confirm ? "; you confirm each condition" : "");
  }
  $("assess-kind").addEventListener("change", showDefaults);

  function say(text, isError) {
    const out = $("assess-message");
    out.className = isError ? "error" : "";
    out.textContent = text;
  }

  // ---- the commands ----
  $("assess-start").addEventListener("click", () => {
    const kind = $("assess-kind").value;
    const options = {};
    const trial = $("assess-trial-s").value;
    const settle = $("assess-settle-s").value;
    if (trial !== "") options.trial_s = Number(trial);
    if (settle !== "") options.settle_s = Number(settle);
    assess.refusal = null;
    assess.cancelled = null;
    say(`starting ${kind}…`, false);
    page
      .request("assess_start", { kind, options })
      .then((r) => {
        say(`${KIND_WORDS[kind] || kind} started`, false);
        beginRun(r.assessment);
      })
      .catch((e) => refused("assess_start", e));
  });
  $("assess-confirm").addEventListener("click", () => {
    page
      .request("assess_confirm")
      .then((r) => {
        say("confirmed: the condition starts", false);
        showProgress(r.assessment);
      })
      .catch((e) => refused("assess_confirm", e));
  });
  $("assess-cancel").addEventListener("click", () => {
    page
      .request("assess_cancel")
      // the stream's cancel (with the reason) may come first: it is not overwritten
      .then(() => assess.cancelled || say("cancelled: nothing is stored", false))
      .catch((e) => refused("assess_cancel", e));
  });

  function refused(cmd, e) {
    assess.refusal = { cmd, code: e.code || "", message: e.message };
    say(`${cmd} refused: ${e.message}`, true);
  }

  // A new run: the previous one's prompts, result and leans go.
  function resetRun() {
    assess.prompts = [];
    assess.subjectPrompt = "";
    assess.therapistPrompt = "";
    assess.result = null;
    assess.resultId = null;
    assess.reportUrl = null;
    assess.cancelled = null;
    assess.reached = new Array(8).fill(null);
    assess.reference = null;
    assess.phaseEndT = null;
    assess.phaseLengthS = null;
    $("assess-result").hidden = true;
    $("assess-report").hidden = true;
    for (const id of ["assess-report-newtab", "assess-csv", "assess-c3d"]) $(id).hidden = true;
    showPrompts();
  }

  function beginRun(progress) {
    // the first prompts come before the reply: a run they began is kept
    if (!assess.running) resetRun();
    showProgress(progress);
  }

  // ---- the stream ----
  page.on("message", (msg) => {
    if (msg.type === "assessment") onAssessment(msg);
    else if (msg.type === "com" && assess.running && assess.running.kind === "limits_of_stability") onLosCom(msg);
  });
  page.on("status", (s) => {
    if (!("assessment" in s)) return;
    if (s.assessment && !assess.running) resetRun();
    if (s.assessment) showProgress(s.assessment);
    else if (assess.running) showProgress(null);
  });
  page.on("role", (role) => {
    const control = role === "control";
    $("assess-controls").hidden = !control;
    $("assess-readonly").hidden = control;
  });

  function onAssessment(m) {
    if (!assess.running && (m.event === "prompt" || m.event === "phase")) resetRun();
    const progress = {
      kind: m.kind,
      subject: m.subject,
      phase: m.phase || (assess.running ? assess.running.phase : null),
      trial: m.trial,
      trials: m.trials,
      condition: m.condition,
      remaining_s: m.remaining_s === undefined ? null : m.remaining_s,
      started_t: assess.running ? assess.running.started_t : m.t,
    };
    switch (m.event) {
      case "prompt":
        assess.prompts.push({ audience: m.audience, text: m.text, trial: m.trial });
        if (m.audience === "subject") assess.subjectPrompt = m.text;
        else assess.therapistPrompt = m.text;
        showProgress(progress);
        break;
      case "phase":
        if (m.phase !== "awaiting_confirm") assess.therapistPrompt = "";
        assess.phaseLengthS = m.remaining_s === undefined ? null : m.remaining_s;
        assess.phaseEndT = m.remaining_s === undefined ? null : m.t + m.remaining_s;
        if (m.kind === "limits_of_stability" && m.phase === "measuring") startLean(m);
        showProgress(progress, true);
        break;
      case "finished":
        assess.therapistPrompt = "";
        assess.result = m.result;
        showProgress(null);
        showResult(m.result);
        break;
      case "stored":
        if (assess.result && m.subject === assess.result.subject) showStored(m.id, m.subject);
        break;
      case "not_stored":
        say(`the result was not stored: ${m.text}`, true);
        break;
      case "cancelled":
        assess.cancelled = m.text;
        assess.therapistPrompt = "";
        say(`the assessment was cancelled (${m.text}): nothing is stored`, true);
        showProgress(null);
        break;
      default:
        break;
    }
    showPrompts();
  }

  function conditionWords(c) {
    if (!c) return "";
    if (c.direction) return `lean ${c.direction.replace("_", " ")}`;
    return `${c.surface} surface, eyes ${c.eyes}`;
  }

  function showProgress(p, fromPhase) {
    assess.running = p;
    const running = !!p;
    $("assess-start").disabled = running || dash.role !== "control";
    $("assess-cancel").disabled = !running || dash.role !== "control";
    $("assess-progress").hidden = !running;
    if (!running) {
      assess.phase = null;
      $("assess-title").textContent = assess.result ? "The assessment is finished." : "No assessment is running.";
      $("assess-phase").textContent = "";
      $("assess-left").textContent = "";
      $("assess-progress").value = 0;
      $("assess-confirm").hidden = true;
      $("assess-therapist").textContent = "";
      $("assess-prompt").textContent = assess.subjectPrompt;
      return;
    }
    if (!fromPhase && p.remaining_s !== null && p.remaining_s !== undefined && (p.phase !== assess.phase || assess.phaseEndT === null)) {
      // from assess_status / status: the phase's end in the daemon's time
      assess.phaseEndT = latestT() + p.remaining_s;
      assess.phaseLengthS = Math.max(p.remaining_s, assess.phaseLengthS || 0);
    }
    assess.phase = p.phase;
    $("assess-title").textContent = `${KIND_WORDS[p.kind] || p.kind}, subject ${p.subject}: trial ${p.trial + 1} of ${p.trials}, ${conditionWords(p.condition)}`;
    $("assess-phase").textContent = PHASE_WORDS[p.phase] || p.phase || "";
    const waiting = p.phase === "awaiting_confirm";
    $("assess-confirm").hidden = !waiting;
    $("assess-confirm").disabled = !waiting || dash.role !== "control";
    $("assess-therapist").textContent = waiting ? assess.therapistPrompt : "";
    $("assess-prompt").textContent = assess.subjectPrompt;
    $("assess-los-figure").hidden = p.kind !== "limits_of_stability";
    tick();
  }

  function showPrompts() {
    $("assess-prompts").replaceChildren(
      ...assess.prompts.map((x) => {
        const li = document.createElement("li");
        li.className = x.audience;
        li.textContent = `${x.audience === "therapist" ? "to you" : "to the subject"}: ${x.text}`;
        return li;
      }),
    );
  }

  // The daemon's time now: the newest tick the page has (the stream lags the board by the
  // live filter; a countdown in the page's own clock would run ahead at replay speeds).
  function latestT() {
    const ts = [dash.lastCom && dash.lastCom.t, dash.lastCop && dash.lastCop.t].filter((t) => typeof t === "number");
    return ts.length ? Math.max(...ts) : 0;
  }

  function tick() {
    if (!assess.running || assess.phaseEndT === null || !assess.phaseLengthS) {
      $("assess-left").textContent = assess.running && assess.phase === "awaiting_confirm" ? "until you confirm" : "";
      $("assess-progress").value = 0;
      return;
    }
    const left = Math.max(0, assess.phaseEndT - latestT());
    const done = Math.min(1, Math.max(0, 1 - left / assess.phaseLengthS));
    $("assess-progress").value = done;
    $("assess-left").textContent = `${Math.ceil(left)} s left`;
    assess.leftS = left;
  }
  setInterval(() => {
    tick();
    if (assess.running && assess.running.kind === "limits_of_stability") drawLos();
  }, 250);

  // ---- limits of stability: the CoM's ground projection, the 8 targets, the reached points ----
  function startLean(m) {
    // the reference stance: the mean CoM over the last second (the daemon's is the last second
    // of the settle, as here)
    const recent = dash.trail.filter((s) => s.com && s.t > m.t - 1 && s.t <= m.t + 0.1);
    if (recent.length) {
      const sum = recent.reduce((a, s) => [a[0] + s.com[0], a[1] + s.com[1]], [0, 0]);
      assess.reference = [sum[0] / recent.length, sum[1] / recent.length];
    } else if (dash.lastCom) {
      assess.reference = dash.lastCom.com_board_mm.slice();
    }
    assess.leanIndex = m.condition && m.condition.direction ? DIRECTIONS.indexOf(m.condition.direction) : -1;
  }

  function onLosCom(msg) {
    if (assess.phase !== "measuring" || !assess.reference || assess.leanIndex < 0 || !msg.com_board_mm) return;
    const d = [msg.com_board_mm[0] - assess.reference[0], msg.com_board_mm[1] - assess.reference[1]];
    const u = unit(assess.leanIndex);
    const along = d[0] * u[0] + d[1] * u[1];
    const best = assess.reached[assess.leanIndex];
    if (best === null || along > best) assess.reached[assess.leanIndex] = along;
  }

  function drawLos() {
    const canvas = $("assess-los");
    const g = canvas.getContext("2d");
    const w = canvas.width;
    const h = canvas.height;
    const scale = (Math.min(w, h) / 2 - 30) / LOS_RANGE_MM;
    const px = (p) => [w / 2 + p[0] * scale, h / 2 - p[1] * scale];
    g.clearRect(0, 0, w, h);
    g.strokeStyle = "#ccc";
    g.lineWidth = 1;
    g.fillStyle = "#444";
    g.font = "13px system-ui";
    for (const r of [50, 100, 150, 200]) {
      g.beginPath();
      g.arc(w / 2, h / 2, r * scale, 0, 2 * Math.PI);
      g.stroke();
      g.fillText(`${r} mm`, w / 2 + 3, h / 2 - r * scale + 13);
    }
    // the 8 targets: a spoke each, the current one bold
    for (let i = 0; i < 8; i++) {
      const end = px(unit(i).map((v) => v * LOS_RANGE_MM));
      g.strokeStyle = i === assess.leanIndex && assess.running ? "#009E73" : "#999";
      g.lineWidth = i === assess.leanIndex && assess.running ? 4 : 1.5;
      g.beginPath();
      g.moveTo(w / 2, h / 2);
      g.lineTo(end[0], end[1]);
      g.stroke();
      g.fillStyle = "#222";
      g.fillText(DIRECTIONS[i].replace("_", " "), end[0] - 30, end[1] + (unit(i)[1] > 0 ? -4 : 14));
    }
    // the reached excursions (a lean not yet made counts 0, as in the daemon's polygon)
    const points = assess.reached.map((e, i) => unit(i).map((v) => v * Math.max(0, e || 0)));
    g.strokeStyle = "#0072B2";
    g.fillStyle = "rgba(0, 114, 178, 0.15)";
    g.lineWidth = 2;
    g.beginPath();
    points.forEach((p, i) => (i ? g.lineTo(...px(p)) : g.moveTo(...px(p))));
    g.closePath();
    g.fill();
    g.stroke();
    g.fillStyle = "#0072B2";
    points.forEach((p, i) => {
      if (assess.reached[i] === null) return;
      const q = px(p);
      g.beginPath();
      g.arc(q[0], q[1], 5, 0, 2 * Math.PI);
      g.fill();
    });
    // the daemon's polygon, once the result came
    const stored = assess.result && assess.result.los_polygon_mm;
    if (stored && stored.length === 8) {
      g.strokeStyle = "#D55E00";
      g.setLineDash([6, 4]);
      g.beginPath();
      stored.forEach((p, i) => (i ? g.lineTo(...px(p)) : g.moveTo(...px(p))));
      g.closePath();
      g.stroke();
      g.setLineDash([]);
    }
    // the CoM now, from the reference stance
    if (assess.reference && dash.lastCom && dash.lastCom.com_board_mm && assess.running) {
      const c = dash.lastCom.com_board_mm;
      const q = px([c[0] - assess.reference[0], c[1] - assess.reference[1]]);
      g.fillStyle = "#0072B2";
      g.strokeStyle = "#000";
      g.lineWidth = 2;
      g.beginPath();
      g.rect(q[0] - 9, q[1] - 9, 18, 18);
      g.fill();
      g.stroke();
    }
    assess.losDrawn = (assess.losDrawn || 0) + 1;
  }

  // ---- the result ----
  function measureRows(kind, values) {
    const names = (KEY_MEASURES[kind] || []).filter((n) => values[n]);
    return names.map((n) => [n, values[n].value, values[n].unit]);
  }

  function showResult(result) {
    assess.result = result;
    const values = (result.measures && result.measures.values) || {};
    const rows = measureRows(result.kind, values);
    $("assess-result").hidden = false;
    $("assess-result-title").textContent = `${KIND_WORDS[result.kind] || result.kind} of ${result.subject}: the result`;
    $("assess-measures").tBodies[0].replaceChildren(
      ...rows.map(([name, v, u]) => {
        const tr = document.createElement("tr");
        tr.dataset.measure = name;
        for (const [text, cls] of [[name], [fmt(v, 3), "num"], [u]]) {
          const td = document.createElement("td");
          td.textContent = text;
          if (cls) td.className = cls;
          tr.appendChild(td);
        }
        return tr;
      }),
    );
    const errors = (result.measures && result.measures.errors) || {};
    const n = Object.keys(errors).length;
    $("assess-errors").textContent = n ? `${n} measures could not be computed on this window (the report lists why).` : "";
    if (result.kind === "limits_of_stability") {
      if (result.los_polygon_mm) {
        // the daemon's excursions replace the page's own estimates
        assess.reached = result.los_polygon_mm.map((p, i) => p[0] * unit(i)[0] + p[1] * unit(i)[1]);
      }
      $("assess-los-figure").hidden = false;
      drawLos();
    }
    for (const id of ["assess-report-link", "assess-report-newtab", "assess-csv", "assess-c3d"]) $(id).hidden = true;
    say("finished: storing the result…", false);
  }

  // The store's row of this result: the daemon's `stored` message, after `finished` (the
  // store writes off the 15 Hz path).
  function showStored(id, subject) {
    assess.resultId = id;
    assess.reportUrl = `/api/v1/assessments/${id}/report`;
    const a = $("assess-report-link");
    a.textContent = `Open the report of assessment ${id}`;
    a.hidden = false;
    page.offerReportTab($("assess-report-newtab"), assess.reportUrl);
    page.offerDownloads($("assess-csv"), $("assess-c3d"), `/api/v1/assessments/${id}`);
    say(`finished: stored as assessment ${id}`, false);
    if ($("history-subject").value === subject) loadHistory();
  }

  // The report is a page of its own, framed here (app.js's openReport: a single-use ticket,
  // never the token, in the frame's address), and its button opens it in a new tab.
  $("assess-report-link").addEventListener("click", (ev) => {
    ev.preventDefault();
    page.openReport(assess.reportUrl, $("assess-report"), $("assess-report-newtab"));
  });

  // ---- the subject's past assessments (History view) ----
  function loadHistory() {
    const subject = $("history-subject").value;
    const box = $("assessment-history");
    if (!subject) {
      box.hidden = true;
      return Promise.resolve();
    }
    return page
      .api(`/api/v1/subjects/${encodeURIComponent(subject)}/assessments`)
      .then((r) => {
        assess.history = r;
        box.hidden = false;
        $("assessment-history-subject").textContent = subject;
        const body = $("assessment-list").tBodies[0];
        body.replaceChildren();
        if (!r.assessments.length) {
          const tr = document.createElement("tr");
          const td = document.createElement("td");
          td.colSpan = 5;
          td.textContent = "no guided assessment of this subject yet";
          tr.appendChild(td);
          body.appendChild(tr);
        }
        // newest first, as the sessions
        for (const a of r.assessments.slice().reverse()) {
          const tr = document.createElement("tr");
          tr.dataset.assessment = String(a.id);
          const values = (a.measures && a.measures.values) || {};
          const words = measureRows(a.kind, values)
            .slice(0, 3)
            .map(([n, v, u]) => `${n} ${fmt(v, 3)} ${u}`)
            .join("; ");
          for (const [text, cls] of [[String(a.id), "num"], [a.started_at.replace("T", " ").slice(0, 16)], [a.kind], [words || "–"]]) {
            const td = document.createElement("td");
            td.textContent = text;
            if (cls) td.className = cls;
            tr.appendChild(td);
          }
          const td = document.createElement("td");
          const b = document.createElement("button");
          b.type = "button";
          b.className = "open-assessment-report";
          b.textContent = "Report";
          b.disabled = !a.recording;
          b.addEventListener("click", () => {
            page.openReport(`/api/v1/assessments/${a.id}/report`, $("assessment-history-report"), $("assessment-history-report-newtab"));
            page.offerDownloads($("assessment-history-csv"), $("assessment-history-c3d"), `/api/v1/assessments/${a.id}`);
          });
          td.appendChild(b);
          tr.appendChild(td);
          body.appendChild(tr);
        }
        // the trend's choice: every measure some assessment has, the key ones first
        const pick = $("assessment-trend-measure");
        const chosen = pick.value;
        const names = new Set();
        for (const a of r.assessments) for (const n of KEY_MEASURES[a.kind] || []) if (a.measures.values[n]) names.add(n);
        for (const a of r.assessments) for (const n of Object.keys(a.measures.values || {}).sort()) names.add(n);
        pick.replaceChildren(...[...names].map((n) => new Option(n, n)));
        if (names.has(chosen)) pick.value = chosen;
        drawTrend();
      })
      .catch((e) => say(`assessments: ${e.code}: ${e.message}`, true));
  }
  $("history-subject").addEventListener("change", loadHistory);
  $("assessment-trend-measure").addEventListener("change", drawTrend);
  for (const tab of document.querySelectorAll(".tab")) {
    tab.addEventListener("click", () => {
      if (tab.dataset.view === "assess" && !assess.kinds) loadKinds();
      // app.js refills the subject list first; the choice it keeps is read after
      if (tab.dataset.view === "history") setTimeout(loadHistory, 300);
    });
  }

  // One measure over the subject's assessments, in order (the x axis is the assessment, not
  // time to scale: a few a year or many a day read the same).
  function drawTrend() {
    const canvas = $("assessment-trend");
    const g = canvas.getContext("2d");
    const w = canvas.width;
    const h = canvas.height;
    g.clearRect(0, 0, w, h);
    const name = $("assessment-trend-measure").value;
    const list = (assess.history && assess.history.assessments) || [];
    const points = list.filter((a) => a.measures.values && a.measures.values[name]).map((a) => ({ id: a.id, at: a.started_at, v: a.measures.values[name].value, unit: a.measures.values[name].unit }));
    assess.trendPoints = points;
    g.fillStyle = "#444";
    g.font = "14px system-ui";
    if (!points.length) {
      g.fillText("no assessment has this measure", 20, 30);
      return;
    }
    let lo = Math.min(...points.map((p) => p.v));
    let hi = Math.max(...points.map((p) => p.v));
    if (!(hi > lo)) {
      lo -= 1;
      hi += 1;
    }
    const pad = 0.1 * (hi - lo);
    lo -= pad;
    hi += pad;
    const x = (i) => 70 + (points.length === 1 ? 0.5 : i / (points.length - 1)) * (w - 100);
    const y = (v) => h - 30 - ((v - lo) / (hi - lo)) * (h - 50);
    g.fillText(`${fmt(hi, 3)} ${points[0].unit}`, 2, 16);
    g.fillText(`${fmt(lo, 3)} ${points[0].unit}`, 2, h - 32);
    g.strokeStyle = "#0072B2";
    g.lineWidth = 2;
    g.beginPath();
    points.forEach((p, i) => (i ? g.lineTo(x(i), y(p.v)) : g.moveTo(x(i), y(p.v))));
    g.stroke();
    g.fillStyle = "#0072B2";
    points.forEach((p, i) => {
      g.beginPath();
      g.arc(x(i), y(p.v), 5, 0, 2 * Math.PI);
      g.fill();
      g.fillStyle = "#444";
      g.fillText(`#${p.id} ${p.at.slice(0, 10)}`, x(i) - 40, h - 8);
      g.fillStyle = "#0072B2";
    });
  }

  showProgress(null);
})();
