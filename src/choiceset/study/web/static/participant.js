// The participant's pages: consent, teleoperated demonstrations, learned behaviours, ratings.
"use strict";
(function () {
  const app = document.getElementById("app");
  const errorBox = document.getElementById("error");
  let study = null;
  const learnedCache = {};

  // The session's CSRF token: every same-origin answer carries it; state-changing requests
  // send it back (the server refuses them without it).
  let csrf = "";
  async function api(method, path, body) {
    if (method !== "GET" && !csrf) await api("GET", "/api/state");
    const opts = { method, credentials: "same-origin", headers: {} };
    if (method !== "GET") opts.headers["X-CSRF-Token"] = csrf;
    if (body !== undefined) {
      opts.headers["Content-Type"] = "application/json";
      opts.body = JSON.stringify(body);
    }
    const r = await fetch(path, opts);
    csrf = r.headers.get("X-CSRF-Token") || csrf;
    const j = await r.json().catch(() => ({}));
    if (!r.ok) {
      const d = j.detail;
      const err = new Error(typeof d === "string" ? d : JSON.stringify(d || r.status));
      err.status = r.status;
      throw err;
    }
    return j;
  }
  function fail(e) { errorBox.hidden = false; errorBox.textContent = String(e.message || e); }
  function page(name, html) {
    document.body.dataset.page = name;
    errorBox.hidden = true;
    app.innerHTML = html;
  }
  function esc(s) {
    return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
  }
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

  // ---------------------------------------------------------------- input: gamepad + keyboard
  const keys = new Set();
  let spaceLatch = false; // a Space press between two polls still starts a run
  // Keys steer only on the demonstration page (elsewhere they type and scroll as usual).
  window.addEventListener("keydown", (e) => {
    if (document.body.dataset.page !== "demo" && document.body.dataset.page !== "practice") return;
    keys.add(e.key.toLowerCase());
    if (e.key === " ") spaceLatch = true;
    if (e.key.startsWith("Arrow") || e.key === " ") e.preventDefault();
  });
  window.addEventListener("keyup", (e) => keys.delete(e.key.toLowerCase()));
  function gamepad() {
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    for (const p of pads || []) if (p && p.connected !== false) return p;
    return null;
  }
  // The stick deflection d in the unit disc (radial dead zone, rescaled), and its source.
  function deflection(stick) {
    const pad = gamepad();
    if (pad && pad.axes && pad.axes.length > Math.max(...stick.axes)) {
      let x = stick.sign[0] * pad.axes[stick.axes[0]], y = stick.sign[1] * pad.axes[stick.axes[1]];
      const m = Math.hypot(x, y);
      if (m > stick.dead_zone) {
        const k = Math.min(1, (m - stick.dead_zone) / (1 - stick.dead_zone)) / m;
        return { d: [x * k, y * k], device: "gamepad" };
      }
    }
    const k = keyboardStick();
    const m = Math.hypot(k[0], k[1]);
    if (m > 0) return { d: m > 1 ? [k[0] / m, k[1] / m] : k, device: "keyboard" };
    return { d: [0, 0], device: pad ? "gamepad" : "keyboard" };
  }
  // Analog keyboard: a held key moves its axis towards +-1 at 1 / RAMP_S per second (full
  // deflection after RAMP_S); a released axis returns to 0 at 1 / RETURN_S per second; the pair
  // is kept in the unit disc (docs/study.md, "Input").
  const RAMP_S = 0.6, RETURN_S = 0.15;
  const kb = { x: 0, y: 0, t: null };
  function keyboardStick() {
    const now = performance.now();
    const dt = kb.t === null ? 0 : Math.min(0.25, (now - kb.t) / 1000);
    kb.t = now;
    const tx = (keys.has("arrowright") || keys.has("d") ? 1 : 0) - (keys.has("arrowleft") || keys.has("a") ? 1 : 0);
    const ty = (keys.has("arrowup") || keys.has("w") ? 1 : 0) - (keys.has("arrowdown") || keys.has("s") ? 1 : 0);
    const step = (v, target) => {
      if (target === 0) return Math.sign(v) * Math.max(0, Math.abs(v) - dt / RETURN_S);
      if (Math.sign(v) !== target && v !== 0) v = 0; // reversing starts from the centre
      return target * Math.min(1, Math.abs(v) + dt / RAMP_S);
    };
    kb.x = step(kb.x, tx); kb.y = step(kb.y, ty);
    return [kb.x, kb.y];
  }
  function startPressed() {
    const pad = gamepad();
    const latch = spaceLatch;
    spaceLatch = false;
    return !!(pad && pad.buttons && pad.buttons[0] && pad.buttons[0].pressed) || latch;
  }
  function toInput(scene, d) {
    return d.map((v, i) => {
      const lo = scene.input_low[i], hi = scene.input_high[i];
      return Math.min(hi, Math.max(lo, (lo + hi) / 2 + v * (hi - lo) / 2));
    });
  }
  // States of an input prefix: affine dynamics locally (x = G u + c0), else the server
  // (whose answer may add the scene's trace of the states, e.g. the arm's tool path).
  async function preview(scene, task, demo, inputs, practice) {
    const T = scene.horizon, m = scene.input_dim, d = scene.state_dim;
    if (scene.dynamics.kind === "linear") {
      const u = new Array(T * m).fill(0);
      for (let t = 0; t < T; t++) for (let i = 0; i < m; i++)
        u[t * m + i] = t < inputs.length ? inputs[t][i] : (scene.input_low[i] + scene.input_high[i]) / 2;
      const G = scene.dynamics.G, c0 = scene.dynamics.c0, xs = [];
      for (let t = 0; t <= inputs.length; t++) {
        const x = [];
        for (let k = 0; k < d; k++) {
          const r = t * d + k; let s = c0[r];
          for (let j = 0; j < T * m; j++) s += G[r][j] * u[j];
          x.push(s);
        }
        xs.push(x);
      }
      return { states: xs };
    }
    return await api("POST", `/api/tasks/${task}/preview?${practice ? "practice=true" : `demo=${demo}`}`, { inputs });
  }

  // ---------------------------------------------------------------- pages
  function showConsent() {
    page("consent", `<h2>Consent</h2><div class="consent">${esc(study.consent)}</div>
      <p class="duration" id="duration">This study takes about ${study.minutes} minutes
      (${study.tasks.length} task${study.tasks.length > 1 ? "s" : ""}, ${study.steps} steps).</p>
      <p><label><input type="checkbox" id="agree"> I have read the above and agree to take part.</label></p>
      <button id="consent" disabled>Start the study</button>`);
    const box = document.getElementById("agree"), btn = document.getElementById("consent");
    box.addEventListener("change", () => { btn.disabled = !box.checked; });
    btn.addEventListener("click", async () => {
      btn.disabled = true;
      try { route((await api("POST", "/api/consent", { agree: true })).state); } catch (e) { fail(e); btn.disabled = false; }
    });
  }

  // The run recorder: the scene, the stick indicator, a timer; resolves with the run's inputs.
  function recorderHtml(extra) {
    return `<div class="row"><canvas id="scene" width="480" height="480"></canvas>
      <div><canvas id="stick" class="stick" width="80" height="80"></canvas>
      <p class="muted" id="stickval">stick 0.00, 0.00</p>
      <p class="muted" id="device">No gamepad detected: use the arrow keys or WASD (hold a key to push the stick further).</p>
      <button id="start">Start run</button>${extra}
      <p><progress id="timer" max="1" value="0"></progress> <span id="clock" class="muted"></span></p>
      <p class="status" id="status"></p></div></div>`;
  }
  function recorder(scene, R, onRun, getPreview) {
    const ctx = document.getElementById("scene").getContext("2d");
    const sctx = document.getElementById("stick").getContext("2d");
    const stickEl = document.getElementById("stick"), stickVal = document.getElementById("stickval");
    const status = document.getElementById("status"), startBtn = document.getElementById("start");
    const timer = document.getElementById("timer"), clock = document.getElementById("clock");
    const runS = scene.horizon * scene.step_ms / 1000;
    clock.textContent = `0.0 s of ${runS.toFixed(1)} s`;
    const rec = { recording: false, locked: false, ctx, status, startBtn };
    function poll() { // every animation frame: stick indicator, device note, Start button
      if (!stickEl.isConnected) return;
      const { d, device } = deflection(scene.stick);
      sctx.clearRect(0, 0, 80, 80);
      sctx.strokeStyle = "#999"; sctx.beginPath(); sctx.arc(40, 40, 36, 0, 2 * Math.PI); sctx.stroke();
      sctx.strokeStyle = "#ccc"; sctx.beginPath(); sctx.moveTo(4, 40); sctx.lineTo(76, 40); sctx.moveTo(40, 4); sctx.lineTo(40, 76); sctx.stroke();
      sctx.fillStyle = "#1f77b4"; sctx.beginPath(); sctx.arc(40 + 30 * d[0], 40 - 30 * d[1], 6, 0, 2 * Math.PI); sctx.fill();
      stickVal.textContent = `stick ${d[0].toFixed(2)}, ${d[1].toFixed(2)} (${device})`;
      if (gamepad()) document.getElementById("device").textContent = `Gamepad: ${gamepad().id || "connected"}`;
      if (!rec.recording && !rec.locked && startPressed()) record();
      requestAnimationFrame(poll);
    }
    async function record() {
      if (rec.recording || rec.locked) return;
      rec.recording = true; startBtn.disabled = true;
      const inputs = []; let usedPad = false;
      status.textContent = "Recording…";
      const t0 = performance.now(); // a fixed pace: step t is sampled at t0 + t * step_ms
      for (let t = 0; t < scene.horizon; t++) {
        const { d, device } = deflection(scene.stick);
        if (device === "gamepad") usedPad = true;
        inputs.push(toInput(scene, d));
        const xs = await getPreview(inputs);
        R.draw(ctx, scene, [{ ...xs, agent: true }]);
        timer.value = (t + 1) / scene.horizon;
        clock.textContent = `${((t + 1) * scene.step_ms / 1000).toFixed(1)} s of ${runS.toFixed(1)} s`;
        await sleep(Math.max(0, t0 + (t + 1) * scene.step_ms - performance.now()));
      }
      rec.recording = false;
      try { await onRun(inputs, usedPad ? "gamepad" : "keyboard", rec); } catch (e) { fail(e); startBtn.disabled = false; }
    }
    rec.reset = () => { timer.value = 0; clock.textContent = `0.0 s of ${runS.toFixed(1)} s`; startBtn.disabled = false; rec.locked = false; };
    startBtn.addEventListener("click", record);
    requestAnimationFrame(poll);
    return rec;
  }

  const introduced = {}; // tasks whose instructions (and practice) this page has shown
  async function showInstructions(st) {
    const task = study.tasks[st.task];
    const scene = await api("GET", `/api/tasks/${st.task}/scene?practice=true`);
    const R = Renderers.get(scene);
    page("instructions", `<h2>${esc(task.title)}: instructions</h2>
      <p>${esc(task.instructions)}</p>
      <p class="muted">You will record ${task.demonstrations} run${task.demonstrations > 1 ? "s" : ""} of ${task.seconds_per_run.toFixed(1)} s${task.redos ? `; you may redo each run ${task.redos} time${task.redos > 1 ? "s" : ""}` : ""}. The animation shows the robot with the stick left alone.</p>
      <div class="row"><canvas id="scene" width="480" height="480"></canvas></div>
      <button id="begin">${task.practice ? "Try a practice run" : "Begin"}</button>`);
    const ctx = document.getElementById("scene").getContext("2d");
    const rest = scene.rest && scene.rest.states ? scene.rest
      : await api("POST", `/api/tasks/${st.task}/preview?practice=true`, { inputs: Array.from({ length: scene.horizon }, () => toInput(scene, [0, 0])) });
    (async () => { // a short animation of the task: the robot's motion with the stick at rest
      for (let loop = 0; loop < 3; loop++) for (let t = 1; t <= rest.states.length; t++) {
        if (!ctx.canvas.isConnected) return;
        const layer = { agent: true };
        for (const [key, v] of Object.entries(rest)) layer[key] = Array.isArray(v) && v.length === rest.states.length ? v.slice(0, t) : v;
        R.draw(ctx, scene, [layer]);
        await sleep(Math.max(20, scene.step_ms));
      }
    })();
    document.getElementById("begin").addEventListener("click", () => {
      if (task.practice) showPractice(st); else { introduced[st.task] = true; showDemo(st); }
    });
  }

  async function showPractice(st) {
    const task = study.tasks[st.task];
    const scene = await api("GET", `/api/tasks/${st.task}/scene?practice=true`);
    const R = Renderers.get(scene);
    keys.clear(); spaceLatch = false;
    page("practice", `<h2>${esc(task.title)}: practice run</h2>
      <p><b>Practice: this run is not recorded.</b> ${esc(task.instructions)}</p>` +
      recorderHtml(`<button id="again" hidden>Practise again</button><button id="go" hidden>Start the recorded runs</button>`));
    const first = scene.start || (await preview(scene, st.task, 0, [], true)).states[0];
    R.draw(document.getElementById("scene").getContext("2d"), scene, [{ states: [first], agent: true }]);
    const again = document.getElementById("again"), go = document.getElementById("go");
    const rec = recorder(scene, R, async (inputs, device, r) => {
      r.locked = true;
      r.status.textContent = "Practice run done (not recorded).";
      again.hidden = false; go.hidden = false; go.focus();
    }, (inputs) => preview(scene, st.task, 0, inputs, true));
    again.addEventListener("click", () => { again.hidden = true; go.hidden = true; rec.status.textContent = ""; rec.reset(); });
    go.addEventListener("click", () => { introduced[st.task] = true; showDemo(st); });
  }

  async function showDemo(st) {
    const task = study.tasks[st.task];
    if (st.demo === 0 && st.attempts === 0 && !introduced[st.task]) return showInstructions(st);
    if (st.attempts > 0 && st.redos_left === 0) { // reloaded after the last allowed attempt: keep it
      const res = await api("POST", `/api/tasks/${st.task}/demonstrations`, { index: st.demo, attempt: st.attempts - 1 });
      return route(res.state);
    }
    const scene = await api("GET", `/api/tasks/${st.task}/scene?demo=${st.demo}`);
    const R = Renderers.get(scene);
    keys.clear(); spaceLatch = false;
    const redoNote = task.redos ? ` <span class="muted">(you may redo it ${st.redos_left} more time${st.redos_left === 1 ? "" : "s"})</span>` : "";
    page("demo", `<h2>${esc(task.title)}: run ${st.demo + 1} of ${st.demonstrations}</h2>
      <p>${esc(task.instructions)}${redoNote}</p>` +
      recorderHtml(`<button id="keep" hidden>Keep this run</button><button id="redo" hidden>Redo</button><button id="continue" hidden>Continue</button>`));
    const ctx = document.getElementById("scene").getContext("2d");
    const first = scene.start || (await preview(scene, st.task, st.demo, [])).states[0];
    R.draw(ctx, scene, [{ states: [first], agent: true }]);
    const contBtn = document.getElementById("continue"), keepBtn = document.getElementById("keep"), redoBtn = document.getElementById("redo");
    let next = null, attempt = null;
    async function keep(res, r) {
      R.draw(ctx, scene, [{ ...res, state: undefined, agent: true }]);
      next = res.state;
      r.status.textContent = `Run ${st.demo + 1} saved.`;
      keepBtn.hidden = true; redoBtn.hidden = true;
      contBtn.hidden = false; contBtn.focus();
    }
    const rec = recorder(scene, R, async (inputs, device, r) => {
      r.locked = true;
      r.status.textContent = "Saving…";
      if (!task.redos) { // no redos: the run is the demonstration
        await keep(await api("POST", `/api/tasks/${st.task}/demonstrations`, { index: st.demo, inputs, device }), r);
        return;
      }
      const res = await api("POST", `/api/tasks/${st.task}/attempts`, { index: st.demo, inputs, device });
      R.draw(ctx, scene, [{ ...res, state: undefined, agent: true }]);
      attempt = res.attempt;
      if (res.redos_left <= 0) { // the last attempt allowed is kept
        await keep(await api("POST", `/api/tasks/${st.task}/demonstrations`, { index: st.demo, attempt }), r);
        r.status.textContent = `Run ${st.demo + 1} saved (no redos left).`;
        return;
      }
      r.status.textContent = `Keep this run, or redo it (${res.redos_left} redo${res.redos_left === 1 ? "" : "s"} left).`;
      keepBtn.hidden = false; redoBtn.hidden = false;
      redoBtn.textContent = `Redo (${res.redos_left} left)`;
      keepBtn.focus();
    }, (inputs) => preview(scene, st.task, st.demo, inputs));
    keepBtn.addEventListener("click", async () => {
      keepBtn.disabled = true;
      try { await keep(await api("POST", `/api/tasks/${st.task}/demonstrations`, { index: st.demo, attempt }), rec); }
      catch (e) { fail(e); } finally { keepBtn.disabled = false; }
    });
    redoBtn.addEventListener("click", () => {
      keepBtn.hidden = true; redoBtn.hidden = true; rec.status.textContent = "Redo: record the run again.";
      R.draw(ctx, scene, [{ states: [first], agent: true }]);
      rec.reset();
    });
    contBtn.addEventListener("click", () => route(next));
  }

  async function showLearning(st) {
    page("learning", `<h2>The robot is learning from your runs…</h2><p class="status" id="status">Please wait.</p>`);
    for (;;) {
      // a long poll: the server answers the moment the robot to rate next can be shown (the
      // others may still be learning), when all are learned, or after 10 s
      const r = await api("GET", `/api/tasks/${st.task}/learned?wait=10`);
      if (r.status === "error") { fail(new Error("Learning failed; please tell the experimenter.")); return; }
      if (r.behaviours) learnedCache[st.task] = r.behaviours;
      if (r.status === "done" || (r.behaviours || []).some((b) => b.position === st.position)) break;
      await sleep(100);
    }
    route((await api("GET", "/api/state")).state);
  }

  async function animate(canvases, behaviour, stepMs) {
    const T = Math.max(...behaviour.replays.map((r) => r.states.length));
    for (let t = 1; t <= T; t++) {
      behaviour.replays.forEach((rp, k) => {
        const c = canvases[k]; if (!c.isConnected) return;
        Renderers.get(rp.scene).draw(c.getContext("2d"), rp.scene, [{ ...rp, states: rp.states.slice(0, t), agent: true, color: "#ff7f0e" }]);
      });
      await sleep(stepMs);
    }
  }

  async function showRate(st) {
    const cached = () => (learnedCache[st.task] || []).find((x) => x.position === st.position);
    if (!cached()) { // not fetched yet, or learned after the robots shown before it
      const r = await api("GET", `/api/tasks/${st.task}/learned`);
      if (r.behaviours) learnedCache[st.task] = r.behaviours;
      if (!cached()) return showLearning(st);
    }
    const b = cached();
    const task = study.tasks[st.task];
    page("replay", `<h2>${esc(task.title)}: what ${esc(b.label)} learned (${st.position + 1} of ${st.behaviours})</h2>
      <p>Watch how ${esc(b.label)} does the task on its own, in new situations.</p>
      <div class="row" id="replays"></div>
      <button id="replay">Replay</button><button id="rate">Rate ${esc(b.label)}</button>`);
    const holder = document.getElementById("replays");
    const canvases = b.replays.map(() => {
      const c = document.createElement("canvas"); c.width = 360; c.height = 360; holder.appendChild(c); return c;
    });
    const stepMs = Math.max(5, Math.round(b.replays[0].scene.step_ms / 2));
    const rate = document.getElementById("rate");
    rate.disabled = true; // rate after watching the behaviour once
    animate(canvases, b, stepMs).then(() => { rate.disabled = false; });
    document.getElementById("replay").addEventListener("click", () => animate(canvases, b, stepMs));
    rate.addEventListener("click", () => questionnaire(st, b));
  }

  function questionnaire(st, b) {
    page("questionnaire", `<h2>About ${esc(b.label)}</h2><div id="jspsych-target"></div>`);
    const jsPsych = initJsPsych({ display_element: "jspsych-target" });
    const timeline = [{
      type: jsPsychSurveyLikert,
      preamble: `<p>How much do you agree with each statement about <b>${esc(b.label)}</b>?</p>`,
      questions: study.scales.map((s) => ({ prompt: esc(s.prompt), name: s.name, labels: study.labels, required: true })),
      button_label: "Next",
    }];
    if (study.comments) timeline.push({
      type: jsPsychSurveyText,
      questions: [{ prompt: `Any comments on ${esc(b.label)}? (optional)`, name: "comment", rows: 3, required: false }],
      button_label: "Submit",
    });
    jsPsych.run(timeline).then(async () => {
      const rows = jsPsych.data.get().values();
      const likert = rows.find((r) => r.trial_type === "survey-likert").response; // 0-based points
      const text = rows.find((r) => r.trial_type === "survey-text");
      const comment = text ? (text.response.comment || "") : "";
      try {
        const res = await api("POST", `/api/tasks/${st.task}/answers`, { position: st.position, responses: likert, comment });
        route(res.state);
      } catch (e) { fail(e); }
    });
  }

  function showDone() {
    page("done", `<h2>Thank you!</h2><p>You have finished the study. You can close this page.</p>`);
  }

  // Study progress: every demonstration and every robot rated is one step.
  function stepOf(st) {
    if (st.phase === "done") return study.steps;
    let before = 0;
    for (let i = 0; i < st.task; i++) before += study.tasks[i].demonstrations + study.behaviours;
    const demos = study.tasks[st.task].demonstrations;
    if (st.phase === "demo") return before + st.demo;
    if (st.phase === "learning") return before + demos;
    return before + demos + st.position;
  }
  function route(st) {
    const k = stepOf(st);
    document.getElementById("progress").innerHTML = st.phase === "done" ? "done"
      : `task ${st.task + 1} of ${st.tasks} · step ${k + 1} of ${study.steps} <progress id="studybar" max="${study.steps}" value="${k}"></progress>`;
    const go = { demo: showDemo, learning: showLearning, rate: showRate, done: showDone }[st.phase];
    Promise.resolve(go(st)).catch(fail);
  }

  async function main() {
    study = await api("GET", "/api/study");
    for (const src of study.renderers) { // the study's own renderers (same origin)
      await new Promise((ok, bad) => {
        const el = document.createElement("script");
        el.src = src; el.onload = ok; el.onerror = () => bad(new Error(`cannot load ${src}`));
        document.head.appendChild(el);
      });
    }
    document.getElementById("title").textContent = study.title;
    document.title = study.title;
    let st = null;
    st = (await api("GET", "/api/state")).state;
    if (st) route(st); else showConsent();
  }
  main().catch(fail);
})();
