"""Reports: the paper's comparison of controllers on identical episodes, and episode animations.

    select    which runs pair (same profile, seed, winds and episodes) and what is missing
    stats     summaries and the paired bootstrap
    tables    summary, paired-difference and episode tables (CSV and display)
    figures   learning curves, scatter plots, trajectories + heatmaps, Voronoi partitions
    html      the self-contained report page
    compare   `rlhab report --compare baseline`: all of the above into one folder
    animate   `--animate out.gif`: one episode as a GIF
"""
