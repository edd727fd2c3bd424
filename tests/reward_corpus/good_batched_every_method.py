"""Uses every allowlisted array attribute and many facade functions (lazy numpy imports)."""

import numpy as np


def compute_reward(achieved, subgoal, goal, api):
    x = achieved - goal
    n = x.shape[0]
    facts = [x.ndim, x.size, x.T.shape[0], x.itemsize, x.nbytes, x.real.sum(), x.imag.sum()]
    reductions = [x.sum(), x.mean(), x.max(), x.min(), x.std(), x.var(), x.prod(), x.any()]
    reductions += [x.all(), x.argmax(), x.argmin(), x.trace(), x.item(0)]
    shaped = [x.clip(-1, 1), x.reshape(-1), x.astype(np.float32), x.copy(), x.flatten()]
    shaped += [x.ravel(), x.squeeze(), x.cumsum(), x.cumprod(), x.round(2), x.transpose()]
    shaped += [x.swapaxes(0, 1), x.repeat(2), x.take(0), x.diagonal(), x.conj(), x.argsort()]
    shaped += [x.nonzero()[0], x.dot(x.T)[0], np.sort(x, axis=-1)]
    y = x.copy()
    y.sort(axis=-1)
    listed = x.tolist()
    listed.append([0.0, 0.0, 0.0])
    table = {"a": 1.0}
    table.update({"b": 2.0})
    extras = [listed.pop(), listed.index(listed[0]), listed.count(listed[0]), table.get("a")]
    extras += [list(table.keys()), list(table.values()), list(table.items())]
    text = f"{x[0]} {x.dtype} {float(x[0, 0]):.3f}"
    stats = [np.median(x, axis=-1), np.percentile(x, 50, axis=-1), np.quantile(x, 0.5, axis=-1)]
    stats += [np.einsum("ij,ij->i", x, x), np.cross(x, goal), np.average(x, axis=-1)]
    stats += [np.ptp(x, axis=-1), np.nanmean(x, axis=-1), np.nan_to_num(x), np.isclose(x, x)]
    stats += [np.interp(x[:, 0], [-1.0, 1.0], [0.0, 1.0]), np.hypot(x[:, 0], x[:, 1])]
    used = len(facts) + len(reductions) + len(shaped) + len(extras) + len(text) + len(stats)
    assert used > 0 and n == len(achieved) and y.shape == x.shape
    return -np.linalg.norm(x, axis=-1) + 0.0 * stats[0]
