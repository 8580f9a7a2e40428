"""Summaries of the benchmark's rows: speedups, markdown tables and the plot."""

__all__ = ["speedups", "markdown", "plot", "LEVELS"]

#: Error levels [m] of the summaries: 1e-1 .. 1e-12.
LEVELS = tuple(10.0 ** -k for k in range(1, 13))


def _family(method):
    if not method.startswith("scipy-"):
        return "fp"
    return "numpy" if method.endswith("/numpy") else "scipy"


def _best(rows, level):
    c = [r for r in rows if r["error"] <= level]
    return min(c, key=lambda r: r["seconds"]) if c else None


def _groups(rows):
    """``(problem, n) -> ok rows`` in first-seen order."""
    out = {}
    for r in rows:
        out.setdefault((r["problem"], r["n"]), [])
        if r["status"] == "ok":
            out[(r["problem"], r["n"])].append(r)
    return out


def speedups(rows):
    """Per problem, N and error level 10^-k: the best fastparticles time,
    the best scipy time with the Numba derivative and with the NumPy one,
    reaching that error, and the ratios (scipy / fastparticles)."""
    out = []
    for (prob, n), ok in _groups(rows).items():
        fam = {f: [r for r in ok if _family(r["method"]) == f] for f in ("fp", "scipy", "numpy")}
        for level in LEVELS:
            b = {f: _best(rs, level) for f, rs in fam.items()}
            if not any(b.values()):
                continue
            f, s, p = b["fp"], b["scipy"], b["numpy"]
            out.append(dict(problem=prob, n=n, error_level=level,
                            fp_method=f and f["method"], fp_seconds=f and f["seconds"],
                            scipy_method=s and s["method"], scipy_seconds=s and s["seconds"],
                            numpy_method=p and p["method"], numpy_seconds=p and p["seconds"],
                            speedup=(s["seconds"] / f["seconds"]) if f and s else None,
                            speedup_numpy=(p["seconds"] / f["seconds"]) if f and p else None))
    return out


def _cell(r):
    return f"{r['seconds']:.3g}" if r else "-"


def markdown(rows, levels=(1e-2, 1e-4, 1e-6, 1e-8, 1e-10)):
    """Markdown: per problem and N, each method's least run time [s] that
    reaches each error level (``-``: none did within the budget), and the
    skipped methods with their messages."""
    lines = []
    for (prob, n), ok in _groups(rows).items():
        every = [r for r in rows if r["problem"] == prob and r["n"] == n]
        ref = every[0]["reference"]
        lines += [f"**{prob}, N = {n}** (reference: {ref}); least time [s] to reach a "
                  "max position error of", "",
                  "| method | " + " | ".join(f"{lv:.0e}" for lv in levels) + " |",
                  "|---" * (len(levels) + 1) + "|"]
        for m in dict.fromkeys(r["method"] for r in every):
            rs = [r for r in ok if r["method"] == m]
            skipped = [r for r in every if r["method"] == m and r["status"].startswith("skipped")]
            if skipped:
                lines.append(f"| {m} | {skipped[0]['status']} |" + " |" * (len(levels) - 1))
                continue
            lines.append(f"| {m} | " + " | ".join(_cell(_best(rs, lv)) for lv in levels) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(rows, path):
    """One log-log panel (time against error) per problem and N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _groups(rows)
    probs = list(dict.fromkeys(p for p, _ in groups))
    sizes = list(dict.fromkeys(n for _, n in groups))
    fig, axes = plt.subplots(len(sizes), len(probs), figsize=(6 * len(probs), 4.5 * len(sizes)),
                             squeeze=False)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colors = {m: plt.cm.tab20(i % 20) for i, m in enumerate(methods)}
    style = {"fp": "o-", "scipy": "s--", "numpy": "^:"}
    for (prob, n), ok in groups.items():
        ax = axes[sizes.index(n)][probs.index(prob)]
        for m in methods:
            rs = [r for r in ok if r["method"] == m and r["error"] > 0]
            if rs:
                rs.sort(key=lambda r: -float(r["param"]))  # sweep order: coarse to fine
                ax.loglog([r["seconds"] for r in rs], [r["error"] for r in rs],
                          style[_family(m)], color=colors[m], label=m, ms=4)
        ax.set_title(f"{prob} (N = {n})")
        ax.set_xlabel("warm wall time [s]")
        ax.set_ylabel("max position error at t_end [m]")
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_lines():
            ax.legend(fontsize=7)
    for ax in axes.flat:
        if not ax.get_title():  # a (problem, N) that did not run
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
