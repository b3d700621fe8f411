// The participant's pages: consent, teleoperated demonstrations, learned behaviours, ratings.
"use strict";
(function () {
  const app = document.getElementById("app");
  const errorBox = document.getElementById("error");
  let study = null;
  const learnedCache = {};

  async function api(method, path, body) {
    const opts = { method, credentials: "same-origin", headers: {} };
    if (body !== undefined) {
      opts.headers["Content-Type"] = "application/json";
      opts.body = JSON.stringify(body);
    }
    const r = await fetch(path, opts);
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
    if (document.body.dataset.page !== "demo") return;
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
    const kx = (keys.has("arrowright") || keys.has("d") ? 1 : 0) - (keys.has("arrowleft") || keys.has("a") ? 1 : 0);
    const ky = (keys.has("arrowup") || keys.has("w") ? 1 : 0) - (keys.has("arrowdown") || keys.has("s") ? 1 : 0);
    const m = Math.hypot(kx, ky);
    if (m > 0) return { d: [kx / m, ky / m], device: "keyboard" };
    return { d: [0, 0], device: pad ? "gamepad" : "keyboard" };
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
  // States of an input prefix: affine dynamics locally (x = G u + c0), else the server.
  async function preview(scene, task, demo, inputs) {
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
      return xs;
    }
    return (await api("POST", `/api/tasks/${task}/preview?demo=${demo}`, { inputs })).states;
  }

  // ---------------------------------------------------------------- pages
  function showConsent() {
    page("consent", `<h2>Consent</h2><div class="consent">${esc(study.consent)}</div>
      <p><label><input type="checkbox" id="agree"> I have read the above and agree to take part.</label></p>
      <button id="consent" disabled>Start the study</button>`);
    const box = document.getElementById("agree"), btn = document.getElementById("consent");
    box.addEventListener("change", () => { btn.disabled = !box.checked; });
    btn.addEventListener("click", async () => {
      btn.disabled = true;
      try { route((await api("POST", "/api/consent", { agree: true })).state); } catch (e) { fail(e); btn.disabled = false; }
    });
  }

  async function showDemo(st) {
    const task = study.tasks[st.task];
    const scene = await api("GET", `/api/tasks/${st.task}/scene?demo=${st.demo}`);
    const R = Renderers.get(scene);
    keys.clear(); spaceLatch = false;
    page("demo", `<h2>${esc(task.title)}: run ${st.demo + 1} of ${st.demonstrations}</h2>
      <p>${esc(task.instructions)}</p>
      <div class="row"><canvas id="scene" width="480" height="480"></canvas>
      <div><canvas id="stick" class="stick" width="80" height="80"></canvas>
      <p class="muted" id="device">No gamepad detected: use the arrow keys or WASD.</p>
      <button id="start">Start run</button><button id="continue" hidden>Continue</button>
      <p class="status" id="status"></p></div></div>`);
    const ctx = document.getElementById("scene").getContext("2d");
    const sctx = document.getElementById("stick").getContext("2d");
    const status = document.getElementById("status");
    const startBtn = document.getElementById("start"), contBtn = document.getElementById("continue");
    let recording = false, done = false, next = null;
    R.draw(ctx, scene, [{ states: [scene.start || (await preview(scene, st.task, st.demo, []))[0]], agent: true }]);
    // Poll the gamepad every animation frame: stick indicator, device note, Start button.
    const stickEl = document.getElementById("stick");
    function poll() {
      if (!stickEl.isConnected) return;
      const { d, device } = deflection(scene.stick);
      sctx.clearRect(0, 0, 80, 80);
      sctx.strokeStyle = "#999"; sctx.beginPath(); sctx.arc(40, 40, 36, 0, 2 * Math.PI); sctx.stroke();
      sctx.fillStyle = "#1f77b4"; sctx.beginPath(); sctx.arc(40 + 30 * d[0], 40 - 30 * d[1], 6, 0, 2 * Math.PI); sctx.fill();
      if (gamepad()) document.getElementById("device").textContent = `Gamepad: ${gamepad().id || "connected"} (${device})`;
      if (!recording && !done && startPressed()) record();
      requestAnimationFrame(poll);
    }
    requestAnimationFrame(poll);
    async function record() {
      if (recording || done) return;
      recording = true; startBtn.disabled = true;
      const inputs = []; let usedPad = false;
      status.textContent = "Recording…";
      const t0 = performance.now(); // a fixed pace: step t is sampled at t0 + t * step_ms
      for (let t = 0; t < scene.horizon; t++) {
        const { d, device } = deflection(scene.stick);
        if (device === "gamepad") usedPad = true;
        inputs.push(toInput(scene, d));
        const xs = await preview(scene, st.task, st.demo, inputs);
        R.draw(ctx, scene, [{ states: xs, agent: true }]);
        await sleep(Math.max(0, t0 + (t + 1) * scene.step_ms - performance.now()));
      }
      status.textContent = "Saving…";
      try {
        const res = await api("POST", `/api/tasks/${st.task}/demonstrations`,
          { index: st.demo, inputs, device: usedPad ? "gamepad" : "keyboard" });
        R.draw(ctx, scene, [{ states: res.states, agent: true }]);
        done = true; next = res.state;
        status.textContent = `Run ${st.demo + 1} saved.`;
        contBtn.hidden = false; contBtn.focus();
      } catch (e) { fail(e); recording = false; startBtn.disabled = false; }
    }
    startBtn.addEventListener("click", record);
    contBtn.addEventListener("click", () => route(next));
  }

  async function showLearning(st) {
    page("learning", `<h2>The robot is learning from your runs…</h2><p class="status" id="status">Please wait.</p>`);
    for (;;) {
      const r = await api("GET", `/api/tasks/${st.task}/learned`);
      if (r.status === "done") { learnedCache[st.task] = r.behaviours; break; }
      if (r.status === "error") { fail(new Error("Learning failed; please tell the experimenter.")); return; }
      await sleep(400);
    }
    route((await api("GET", "/api/state")).state);
  }

  async function animate(canvases, behaviour, stepMs) {
    const T = Math.max(...behaviour.replays.map((r) => r.states.length));
    for (let t = 1; t <= T; t++) {
      behaviour.replays.forEach((rp, k) => {
        const c = canvases[k]; if (!c.isConnected) return;
        Renderers.get(rp.scene).draw(c.getContext("2d"), rp.scene, [{ states: rp.states.slice(0, t), agent: true, color: "#ff7f0e" }]);
      });
      await sleep(stepMs);
    }
  }

  async function showRate(st) {
    if (!learnedCache[st.task]) {
      const r = await api("GET", `/api/tasks/${st.task}/learned`);
      if (r.status !== "done") return showLearning(st);
      learnedCache[st.task] = r.behaviours;
    }
    const b = learnedCache[st.task].find((x) => x.position === st.position);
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

  function route(st) {
    document.getElementById("progress").textContent = st.phase === "done" ? "" : `task ${st.task + 1} of ${st.tasks}`;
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
