"""Shared matplotlib set-up for the step figures (the report's PNGs and the notebooks' plots)."""

from __future__ import annotations


def pyplot(headless: bool = True):
    """``matplotlib.pyplot``, with the non-interactive Agg backend selected when ``headless``.

    ``force=False``: inside Jupyter the inline backend already chosen is kept, so the same
    figure functions serve the notebook and the PDF report.
    """
    import matplotlib

    if headless:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


#: Width of the report's text column (A4, 2 cm margins), inches: figures are drawn at this
#: width (or a fraction of it) so that their text prints at the size it was drawn.
A4_TEXT_WIDTH_IN = 6.7


def tidy_ticks(ax, n: int = 4) -> None:
    """At most ``n`` ticks per axis (so tick labels cannot run together), 7-pt labels; for 3-D
    axes also the z axis."""
    from matplotlib.ticker import MaxNLocator

    axes = [ax.xaxis, ax.yaxis] + ([ax.zaxis] if hasattr(ax, "zaxis") else [])
    for a in axes:
        a.set_major_locator(MaxNLocator(n))
    ax.tick_params(labelsize=7)


def legend_outside(fig, ax=None, ncol: int = 3, fontsize: float = 7) -> None:
    """One legend for the figure, under the axes (outside the data), from ``ax`` or every axis.

    The figure must use ``layout="constrained"`` so that the legend's space is reserved.
    """
    axes = [ax] if ax is not None else fig.axes
    handles, labels = [], []
    for a in axes:
        for h, lab in zip(*a.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(h)
                labels.append(lab)
        if a.get_legend() is not None:
            a.get_legend().remove()
    if handles:
        # as many columns as fit the figure's width (a legend wider than the figure is clipped)
        width_in = min(fig.get_size_inches()[0], A4_TEXT_WIDTH_IN)  # for_a4 may shrink it
        entry_in = max(len(lab) for lab in labels) * 0.55 * fontsize / 72 + 0.45
        fit = max(1, int(width_in * 0.95 // entry_in))
        fig.legend(handles, labels, loc="outside lower center",
                   ncol=max(1, min(ncol, len(labels), fit)), fontsize=fontsize, frameon=False)


def legend_beside(ax, where: str = "right", fontsize: float = 7, handles=None, labels=None,
                  ncol: int = 1):
    """The axes' legend outside its data: to the right (``where="right"``) or under the x
    label (``"below"``); ``fig.tight_layout()`` / constrained layout leave room for it."""
    kw = ({"loc": "upper left", "bbox_to_anchor": (1.02, 1.0)} if where == "right" else
          {"loc": "upper center", "bbox_to_anchor": (0.5, -0.22), "ncol": max(ncol, 2)})
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(handles, labels, fontsize=fontsize, frameon=False, borderaxespad=0.0,
                     **({"ncol": ncol} if where == "right" else {}), **kw)


def for_a4(fig, width_in: float = A4_TEXT_WIDTH_IN, max_pt: float = 8.0, title_pt: float = 9.0):
    """Size a figure for the report's A4 text column and cap its text sizes, so that it prints
    at (about) the size it was drawn: at most ``width_in`` wide (the height shrinks by the
    square root of the width ratio, so that panels keep room), titles at most ``title_pt``,
    every other text at most ``max_pt``. Re-runs ``tight_layout`` unless the figure uses a
    layout engine. Returns the figure."""
    from matplotlib.text import Text

    w, h = fig.get_size_inches()
    if w > width_in:
        fig.set_size_inches(width_in, h * (width_in / w) ** 0.5)
    titles = {id(fig._suptitle)} if getattr(fig, "_suptitle", None) is not None else set()
    for ax in fig.axes:
        titles |= {id(ax.title), id(getattr(ax, "_left_title", None)),
                   id(getattr(ax, "_right_title", None))}
    for t in fig.findobj(Text):
        cap = title_pt if id(t) in titles else max_pt
        if t.get_fontsize() > cap:
            t.set_fontsize(cap)
    import textwrap

    fw = fig.get_size_inches()[0]
    for ax in fig.axes:  # a title wider than its axes is wrapped (it would run into the next)
        t = ax.title
        text = t.get_text()
        chars = max(12, int(ax.get_position().width * fw * 72 / (0.48 * t.get_fontsize())))
        if len(text) > chars and "\n" not in text:
            t.set_text("\n".join(textwrap.wrap(text, chars)))
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    return fig
