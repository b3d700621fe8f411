// Task renderers, keyed by the scene's "renderer" (a task id prefix; see docs/study.md).
// A renderer draws a scene and trajectories (lists of states) on a 2-D canvas. "generic"
// draws the first two state coordinates (the 2-D projection used for tasks without one).
"use strict";
(function () {
  function frame(ctx, scene) {
    const [[x0, x1], [y0, y1]] = scene.bounds;
    const w = ctx.canvas.width, h = ctx.canvas.height;
    const s = Math.min(w / (x1 - x0), h / (y1 - y0));
    return {
      px: (p) => [(p[0] - x0) * s, h - (p[1] - y0) * s],
      scale: s,
    };
  }
  function path(ctx, f, states, color, width, dash) {
    if (!states || states.length === 0) return;
    ctx.save();
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash || []);
    ctx.beginPath();
    states.forEach((x, i) => { const [u, v] = f.px(x); if (i) ctx.lineTo(u, v); else ctx.moveTo(u, v); });
    ctx.stroke();
    ctx.restore();
  }
  function disc(ctx, f, p, r, fill, pxr) {
    const [u, v] = f.px(p);
    ctx.beginPath(); ctx.arc(u, v, pxr !== undefined ? pxr : r * f.scale, 0, 2 * Math.PI);
    ctx.fillStyle = fill; ctx.fill();
  }
  function trajectories(ctx, f, layers) {
    for (const L of layers) {
      path(ctx, f, L.states, L.color || "#1f77b4", L.width || 3, L.dash);
      if (L.agent && L.states.length) disc(ctx, f, L.states[L.states.length - 1], 0, L.color || "#1f77b4", 7);
    }
  }
  const generic = {
    draw(ctx, scene, layers) {
      ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height);
      const f = frame(ctx, scene);
      trajectories(ctx, f, layers);
    },
  };
  const lavaworld = {
    draw(ctx, scene, layers) {
      ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height);
      const f = frame(ctx, scene);
      disc(ctx, f, scene.lava, scene.lava_radius * 1.8, "rgba(230, 80, 20, 0.15)");
      disc(ctx, f, scene.lava, scene.lava_radius, "#d62728");
      disc(ctx, f, scene.start, 0, "#888", 9);
      disc(ctx, f, scene.goal, 0, "#2ca02c", 11);
      path(ctx, f, [scene.start, scene.goal], "#bbb", 1, [4, 4]);
      trajectories(ctx, f, layers);
    },
  };
  const registry = { generic, lavaworld };
  window.Renderers = {
    registry,
    // the longest registered prefix of the task id, else the scene's renderer, else generic
    get(scene) {
      let best = "";
      for (const name of Object.keys(registry))
        if (scene.task_id && scene.task_id.startsWith(name) && name.length > best.length) best = name;
      return registry[best] || registry[scene.renderer] || generic;
    },
    register(name, renderer) { registry[name] = renderer; },
  };
})();
