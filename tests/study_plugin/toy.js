// A study renderer plugin (tests): draws like the generic renderer, with a grey frame.
"use strict";
Renderers.register("toy-", {
  draw(ctx, scene, layers) {
    Renderers.registry.generic.draw(ctx, scene, layers);
    ctx.strokeStyle = "#999";
    ctx.strokeRect(0, 0, ctx.canvas.width, ctx.canvas.height);
  },
});
