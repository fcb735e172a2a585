"""The paper's experiments, by the name `drake-avic reproduce NAME` takes (each a module here)."""

EXPERIMENTS = ("h1", "h2", "h3", "h4")
