// Experimenter page: progress, per-participant data, exports and statistics.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  async function get(path) {
    const r = await fetch(path, { credentials: "same-origin" });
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
    $("progress").innerHTML = `<p>${p.participants.length} participants, ${done} finished
      (${p.demonstrations_per_participant} demonstrations and ${p.ratings_per_participant} ratings each).</p>` +
      table(["#", "participant", "order", "phase", "task", "demonstrations", "rated", "errors"],
        p.participants.map((x) => [x.seq, `<a href="#" data-pid="${esc(x.participant)}">${esc(x.participant)}</a>`,
          esc(x.order.join(", ")), esc(x.phase), x.task === null ? "–" : x.task, x.demonstrations, x.rated, esc(x.errors.join("; "))]));
    document.querySelectorAll("a[data-pid]").forEach((a) => a.addEventListener("click", (e) => { e.preventDefault(); participant(a.dataset.pid); }));
  }
  async function participant(pid) {
    const d = await get(`/api/experimenter/participants/${encodeURIComponent(pid)}`);
    const answers = d.answers.map((a) => [a.task, esc(a.learner), a.position, esc(a.scale), a.value]);
    const learned = d.learned.map((l) => [l.task, esc(l.learner), l.position, esc(l.weights.map((w) => w.toFixed(3)).join(", ")), fmt(l.seconds, 2)]);
    $("participant").innerHTML = `<p>${esc(pid)}: ${esc(d.state.phase)}, ${d.demonstrations.length} demonstrations
      (${esc([...new Set(d.demonstrations.map((x) => x.device))].join(", "))}).</p>` +
      table(["task", "learner", "position", "posterior-mean weights", "seconds"], learned) +
      table(["task", "learner", "position", "scale", "value (1-7)"], answers) +
      d.comments.map((c) => `<p class="muted">${esc(c.learner)}: “${esc(c.text)}”</p>`).join("") +
      `<p><button id="withdraw">Withdraw ${esc(pid)} (delete all their data)</button></p>`;
    $("withdraw").addEventListener("click", async () => {
      if (!window.confirm(`Delete every record of ${pid}? This cannot be undone.`)) return;
      const r = await fetch(`/api/experimenter/participants/${encodeURIComponent(pid)}/withdraw`,
        { method: "POST", credentials: "same-origin", headers: { "Content-Type": "application/json" }, body: "{}" });
      if (!r.ok) { fail(new Error(`withdraw failed: HTTP ${r.status}`)); return; }
      $("participant").innerHTML = `<p class="muted">${esc(pid)} withdrawn: their data is deleted.</p>`;
      progress().then(stats).catch(fail);
    });
  }
  function exports() {
    const names = ["study.zip", "answers.csv", "answers.parquet", "participants.csv", "learned.csv", "comments.csv"];
    $("exports").innerHTML = names.map((n) => `<a href="/api/experimenter/export/${n}" download>${n}</a>`).join(" · ") +
      `<br><span class="muted">study.zip holds every table (CSV and Parquet), the demonstrations as choiceset demonstration files (.npz), statistics.json and the figure.</span>`;
  }
  async function stats() {
    $("figure").src = `/api/experimenter/figure.svg?t=${Date.now()}`;
    const s = await get("/api/experimenter/stats");
    let html = `<p class="muted">${esc(s.method.omnibus)}; post hoc: ${esc(s.method.post_hoc)}; effect sizes: ${esc(s.method.effect_sizes)}.</p>`;
    for (const [name, r] of Object.entries(s.scales)) {
      html += `<h3>${esc(name)} (n = ${r.n})</h3>`;
      html += table(["learner", "mean", "SE"], s.learners.map((l) => [esc(l), fmt(r.descriptives[l].mean, 2), fmt(r.descriptives[l].se, 2)]));
      if (r.note) { html += `<p class="muted">${esc(r.note)}</p>`; continue; }
      const a = r.rm_anova, f = r.friedman;
      html += `<p>RM-ANOVA: F(${fmt(a.ddof1, 0)}, ${fmt(a.ddof2, 0)}) = ${fmt(a.F, 2)}, p = ${fmt(a.p_unc)},
        p<sub>GG</sub> = ${fmt(a.p_gg_corr)} (ε = ${fmt(a.eps_gg, 2)}, Mauchly p = ${fmt(a.mauchly_p)}), η²<sub>G</sub> = ${fmt(a.ng2)}.
        Friedman: Q(${fmt(f.ddof, 0)}) = ${fmt(f.Q, 2)}, p = ${fmt(f.p_unc)}, Kendall W = ${fmt(f.kendall_w)}.</p>`;
      html += table(["A", "B", "mean A−B", "t", "p (Holm)", "d_z", "Wilcoxon W", "p (Holm)", "r_rb"],
        r.pairwise.map((p) => [esc(p.A), esc(p.B), fmt(p.mean_diff, 2), fmt(p.t, 2), fmt(p.p_t_holm), fmt(p.d_z, 2), fmt(p.wilcoxon_w, 1), fmt(p.p_wilcoxon_holm), fmt(p.rank_biserial, 2)]));
    }
    $("stats").innerHTML = html;
    document.body.dataset.stats = "ready";
  }
  function fail(e) { $("error").hidden = false; $("error").textContent = String(e.message || e); }
  $("refresh").addEventListener("click", () => { progress().catch(fail); stats().catch(fail); });
  exports();
  progress().then(stats).catch(fail);
})();
