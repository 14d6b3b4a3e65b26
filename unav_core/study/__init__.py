"""The paper's study: methods, worlds, the experiment grid, evaluation and results."""
