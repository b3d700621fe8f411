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
      x0,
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
  // The Franka arm tasks (scene builder choiceset.study._arm): a top-down (x, y) or side
  // (y, z) view of the tool's path, from the server's trace (path, tip, tilt_deg) of the
  // states, or from the states' tool position (scene.layout) when a layer has no trace.
  function armTrace(scene, L) {
    const n = L.states ? L.states.length : 0;
    const [p0, p1] = scene.layout.position, [a0, a1] = scene.layout.axis;
    const path = (L.path || L.states.map((x) => x.slice(p0, p1))).slice(0, n);
    const axis = L.states.map((x) => x.slice(a0, a1));
    return { n, path, axis, tip: L.tip ? L.tip.slice(0, n) : null, tilt: L.tilt_deg ? L.tilt_deg.slice(0, n) : null };
  }
  const arm = {
    draw(ctx, scene, layers) {
      const W = ctx.canvas.width, H = ctx.canvas.height;
      ctx.clearRect(0, 0, W, H);
      const f = frame(ctx, scene), [i0, i1] = scene.plane;
      const pr = (p) => [p[i0], p[i1]];
      const side = scene.view === "side";
      ctx.fillStyle = side ? "#f4f7fb" : "#efe6d8"; // the table top, or the air above it
      ctx.fillRect(0, 0, W, H);
      // the robot's base at the origin
      const [bu, bv] = f.px([0, 0]);
      ctx.fillStyle = "#999"; ctx.fillRect(bu - 10, bv - 10, 20, 20);
      for (const o of scene.objects) {
        ctx.save();
        if (o.shape === "rect") {
          const [u, v] = f.px([o.at[0], o.at[1] + o.size[1]]);
          ctx.fillStyle = o.fill || "transparent"; ctx.strokeStyle = o.stroke || "#333"; ctx.lineWidth = 2;
          ctx.fillRect(u, v, o.size[0] * f.scale, o.size[1] * f.scale);
          ctx.strokeRect(u, v, o.size[0] * f.scale, o.size[1] * f.scale);
        } else if (o.shape === "circle") {
          disc(ctx, f, o.at, o.r, o.fill || "#333");
          if (o.stroke) {
            const [u, v] = f.px(o.at);
            ctx.strokeStyle = o.stroke; ctx.lineWidth = 2;
            ctx.beginPath(); ctx.arc(u, v, o.r * f.scale, 0, 2 * Math.PI); ctx.stroke();
          }
        } else if (o.shape === "cross") {
          const [u, v] = f.px(o.at), r = o.r * f.scale;
          ctx.strokeStyle = o.stroke || "#000"; ctx.lineWidth = 2;
          ctx.beginPath(); ctx.moveTo(u - r, v); ctx.lineTo(u + r, v); ctx.moveTo(u, v - r); ctx.lineTo(u, v + r); ctx.stroke();
        } else if (o.shape === "line") {
          path(ctx, f, o.points, o.stroke || "#333", 4);
        }
        if (o.label) {
          const at = o.at || o.points[0];
          const [u, v] = f.px(o.shape === "line" ? [f.x0 + 0.02, at[1]] : at);
          const r = o.r ? o.r * f.scale : 0;
          ctx.fillStyle = "#333"; ctx.font = "12px sans-serif";
          ctx.fillText(o.label, u + 0.8 * r + 4, v - 0.8 * r - 4);
        }
        ctx.restore();
      }
      // the path with the stick at rest, the start
      path(ctx, f, scene.rest.path.map(pr), "#aaa", 1, [4, 4]);
      disc(ctx, f, pr(scene.rest.path[0]), 0, "#888", 6);
      let last = null;
      for (const L of layers) {
        if (!L.states || !L.states.length) continue;
        const tr = armTrace(scene, L), color = L.color || "#1f77b4";
        path(ctx, f, tr.path.map(pr), color, L.width || 3, L.dash);
        if (tr.tip) path(ctx, f, tr.tip.map(pr), color, 1, [2, 3]);
        if (side) { // the cup's axis every few steps (minus the tool's z axis)
          for (let t = 0; t < tr.n; t += 5) {
            const p = tr.path[t], a = tr.axis[t];
            path(ctx, f, [pr(p), [p[i0] - 0.05 * a[i0], p[i1] - 0.05 * a[i1]]], color, 1);
          }
        }
        last = { tr, color };
      }
      if (last) {
        const { tr, color } = last, t = tr.n - 1, p = tr.path[t], a = tr.axis[t];
        if (side) { // the cup: a mug drawn along its axis
          const [u, v] = f.px(pr(p)), th = Math.atan2(-a[i0], -a[i1]); // 0: upright
          ctx.save(); ctx.translate(u, v); ctx.rotate(th);
          ctx.fillStyle = "#fff"; ctx.strokeStyle = "#333"; ctx.lineWidth = 2;
          ctx.beginPath(); ctx.rect(-12, -26, 24, 26); ctx.fill(); ctx.stroke();
          ctx.fillStyle = "#6f4e37"; ctx.fillRect(-10, -22, 20, 5);
          ctx.restore();
        }
        disc(ctx, f, pr(p), 0, color, 7);
        if (tr.tip) { // the trash, held out along the tool's z axis (under the hand when upright)
          path(ctx, f, [pr(p), pr(tr.tip[t])], "#6b4f2a", 3);
          disc(ctx, f, pr(tr.tip[t]), 0, "#6b4f2a", 4);
        }
        ctx.fillStyle = "#222"; ctx.font = "13px sans-serif";
        const info = tr.tilt ? `cup tilt ${tr.tilt[t].toFixed(0)}°` : `tool height ${(100 * p[2]).toFixed(0)} cm`;
        ctx.fillText(info, 10, 20);
      }
      // the joystick's mapping (what each stick axis moves) and the drawn axes
      ctx.fillStyle = "#444"; ctx.font = "12px sans-serif";
      const J = scene.joystick.labels;
      ctx.fillText(`stick → ${J[0]}, ↑ ${J[1]} (up to ${(100 * scene.joystick.speed).toFixed(0)} cm/s)`, 10, H - 10);
      ctx.textAlign = "right";
      ctx.fillText(`${side ? "side" : "top"} view (${scene.axis_names[0]} →, ${scene.axis_names[1]} ↑)`, W - 10, 20);
      ctx.textAlign = "left";
    },
  };
  const registry = { generic, lavaworld, "arm-": arm };
  window.Renderers = {
    registry,
    // the longest registered prefix of the task id, else the scene's renderer, else generic
    get(scene) {
      let best = "";
      for (const name of Object.keys(registry))
        if (scene.task_id && scene.task_id.startsWith(name) && name.length > best.length) best = name;
      // a task's 3-D view ([[tasks]] view = "3d") is the renderer "<prefix>3d" (arm3d.js)
      if (scene.display === "3d" && registry[`${best}3d`]) return registry[`${best}3d`];
      return registry[best] || registry[scene.renderer] || generic;
    },
    register(name, renderer) { registry[name] = renderer; },
  };
})();
