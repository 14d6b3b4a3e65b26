"""IraqiUNav: goal-conditioned navigation on real Iraqi road networks with Curriculum LSTM-PPO."""

__version__ = "0.1.0"
