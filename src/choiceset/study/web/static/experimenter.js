// Experimenter page: progress, per-participant data, exports and statistics.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  // The session's CSRF token, from any answer; sent back with every POST.
  let csrf = "";
  async function get(path) {
    const r = await fetch(path, { credentials: "same-origin" });
    csrf = r.headers.get("X-CSRF-Token") || csrf;
    const j = await r.json().catch(() => ({}));
    if (!r.ok) throw new Error(typeof j.detail === "string" ? j.detail : `HTTP ${r.status}`);
    return j;
  }
  function esc(s) {
    return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
  }
  const fmt = (v, d = 3) => (v === null || v === undefined ? "–" : typeof v === "number" ? (Math.abs(v) < 1e-3 && v !== 0 ? v.toExponential(2) : v.toFixed(d)) : esc(v));
  function table(head, rows) {
    return `<table><tr>${head.map((h) => `<th>${esc(h)}</th>`).join("")}</tr>${rows.map((r) => `<tr>${r.map((c) => `<td>${c}</td>`).join("")}</tr>`).join("")}</table>`;
  }
  async function progress() {
    const p = await get("/api/experimenter/progress");
    $("title").textContent = `Experimenter: ${p.title}`;
    const done = p.participants.filter((x) => x.phase === "done").length;
    const flagged = p.participants.filter((x) => x.indistinguishable.length).length;
    const rp = p.replay;
    const robots = (x) => x.indistinguishable.length
      ? `<span class="flag">indistinguishable: ${x.indistinguishable.map((q) => `${esc(q.labels.join(" ≈ "))} (task ${q.task}, ${fmt(q.distance, 3)})`).join("; ")}${x.excluded ? "; excluded from the statistics" : ""}</span>`
      : (x.phase === "demo" || x.phase === "learning" ? "–" : `distinct${x.redrawn ? ` after ${x.redrawn} redraw(s)` : ""}`);
    $("progress").innerHTML = `<p>${p.participants.length} participants, ${done} finished
      (${p.demonstrations_per_participant} demonstrations and ${p.ratings_per_participant} ratings each).
      <span class="${flagged ? "flag" : ""}">${flagged} flagged: two robots' replays closer than ${fmt(rp.threshold, 3)} of the view
      (replays from the posterior ${esc(rp.posterior)}; on indistinguishable: ${esc(rp.on_indistinguishable)}).</span></p>` +
      table(["#", "participant", "order", "phase", "task", "demonstrations", "rated", "robots", "errors"],
        p.participants.map((x) => [x.seq, `<a href="#" data-pid="${esc(x.participant)}">${esc(x.participant)}</a>`,
          esc(x.order.join(", ")), esc(x.phase), x.task === null ? "–" : x.task, x.demonstrations, x.rated, robots(x), esc(x.errors.join("; "))]));
    document.querySelectorAll("a[data-pid]").forEach((a) => a.addEventListener("click", (e) => { e.preventDefault(); participant(a.dataset.pid); }));
  }
  async function participant(pid) {
    const d = await get(`/api/experimenter/participants/${encodeURIComponent(pid)}`);
    const answers = d.answers.map((a) => [a.task, esc(a.learner), a.position, esc(a.scale), a.value]);
    const learned = d.learned.map((l) => [l.task, esc(l.learner), l.position, esc(l.weights.map((w) => w.toFixed(3)).join(", ")),
      esc(l.plan.source === "draw" ? `draw ${l.plan.draw}: ${l.plan.weights.map((w) => w.toFixed(3)).join(", ")}` : "posterior mean"), fmt(l.seconds, 2)]);
    const checks = d.checks.flatMap((c) => c.pairs.map((q) => [c.task, esc(q.learners.join(" / ")), fmt(q.distance, 3), q.indistinguishable ? '<span class="flag">indistinguishable</span>' : "distinct", esc(c.action), c.redraws]));
    const redone = d.attempts.filter((a) => a.attempt > 0).length;
    $("participant").innerHTML = `<p>${esc(pid)}: ${esc(d.state.phase)}, ${d.demonstrations.length} demonstrations
      (${esc([...new Set(d.demonstrations.map((x) => x.device))].join(", "))}), ${d.attempts.length} attempts (${redone} redos).</p>` +
      table(["task", "learner", "position", "posterior-mean weights", "replay planned for", "seconds"], learned) +
      table(["task", "robots", "separation", "check", "action", "redraws"], checks) +
      table(["task", "learner", "position", "scale", "value (1-7)"], answers) +
      d.comments.map((c) => `<p class="muted">${esc(c.learner)}: “${esc(c.text)}”</p>`).join("") +
      `<p><button id="withdraw">Withdraw ${esc(pid)} (delete all their data)</button></p>`;
    $("withdraw").addEventListener("click", async () => {
      if (!window.confirm(`Delete every record of ${pid}? This cannot be undone.`)) return;
      const r = await fetch(`/api/experimenter/participants/${encodeURIComponent(pid)}/withdraw`,
        { method: "POST", credentials: "same-origin", headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf }, body: "{}" });
      if (!r.ok) { fail(new Error(`withdraw failed: HTTP ${r.status}`)); return; }
      $("participant").innerHTML = `<p class="muted">${esc(pid)} withdrawn: their data is deleted.</p>`;
      progress().then(stats).catch(fail);
    });
  }
  function exports() {
    const names = ["study.zip", "answers.csv", "answers.parquet", "participants.csv", "learned.csv", "checks.csv", "attempts.csv", "comments.csv"];
    $("exports").innerHTML = names.map((n) => `<a href="/api/experimenter/export/${n}" download>${n}</a>`).join(" · ") +
      `<br><span class="muted">study.zip holds every table (CSV and Parquet), the demonstrations as choiceset demonstration files (.npz), statistics.json and the figure.</span>`;
  }
  async function stats() {
    $("figure").src = `/api/experimenter/figure.svg?t=${Date.now()}`;
    const s = await get("/api/experimenter/stats");
    let html = `<p class="muted">${esc(s.method.omnibus)}; post hoc: ${esc(s.method.post_hoc)}; effect sizes: ${esc(s.method.effect_sizes)}.
      ${s.excluded && s.excluded.length ? `Excluded by the replay check: ${esc(s.excluded.join(", "))}.` : ""}</p>`;
    for (const [name, r] of Object.entries(s.scales)) {
      html += `<h3>${esc(name)} (n = ${r.n} complete participants)</h3>`;
      html += table(["learner", "mean", "SE"], s.learners.map((l) => [esc(l), fmt(r.descriptives[l].mean, 2), fmt(r.descriptives[l].se, 2)]));
      if (!r.pairwise) { html += `<p class="muted">No tests yet: ${esc(r.note || "too few participants")}.</p>`; continue; }
      html += `<ul class="omnibus">${(r.summary || []).map((line) => `<li>${esc(line)}</li>`).join("")}</ul>`;
      if (r.note) html += `<p class="muted">${esc(r.note)}</p>`;
      html += table(["A", "B", "mean A−B", "t", "p (Holm)", "d_z", "Wilcoxon W", "p (Holm)", "r_rb"],
        r.pairwise.map((p) => [esc(p.A), esc(p.B), fmt(p.mean_diff, 2), fmt(p.t, 2), fmt(p.p_t_holm), fmt(p.d_z, 2), fmt(p.wilcoxon_w, 1), fmt(p.p_wilcoxon_holm), fmt(p.rank_biserial, 2)]));
    }
    $("stats").innerHTML = html;
    document.body.dataset.stats = "ready";
  }
  function fail(e) { $("error").hidden = false; $("error").textContent = String(e.message || e); }
  $("refresh").addEventListener("click", () => { progress().catch(fail); stats().catch(fail); });
  $("logout").addEventListener("click", async () => {
    const r = await fetch("/api/experimenter/logout",
      { method: "POST", credentials: "same-origin", headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf }, body: "{}" });
    if (!r.ok) { fail(new Error(`logout failed: HTTP ${r.status}`)); return; }
    window.location.assign("/experimenter");
  });
  exports();
  progress().then(stats).catch(fail);
  setInterval(() => { progress().catch(fail); }, 5000);  // live: flags appear as learning ends
})();
