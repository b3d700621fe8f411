"""Draw the three arm tasks (docs/figures/arm-tasks.png): participant 0's runs aimed at the true
reward, the joystick's best and the robot's best, with each model's ``draw`` report hook.

Run from the repository root: ``python docs/examples/arm_tasks_figure.py`` (extra ``bullet``).
"""

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import choiceset.tasks as tasks

fig, axes = plt.subplots(1, 3, figsize=(12, 4))
for ax, task_id in zip(
    axes, ("arm-constraint-v0", "arm-precision-v0", "arm-coupling-v0"), strict=True
):
    task = tasks.make(task_id, participant=0)
    model, w = task.model, task.true_weights
    ctx = task.sample_contexts(1, np.random.default_rng(3))[0]
    runs = task.human.trajectories(ctx, np.full(3, task.true_index), np.random.default_rng(0))
    model.draw(
        ax,
        ctx,
        {
            "person (3 runs aimed at the true reward)": model.rollout(runs, ctx),
            "joystick's best": model.rollout(model.plan(w, ctx)[None], ctx),
            "robot's best (capability)": model.robot.rollout(model.robot.plan(w, ctx)[None], ctx),
        },
    )
    ax.set_title(task_id)
fig.tight_layout()
fig.savefig("docs/figures/arm-tasks.png", dpi=90)
