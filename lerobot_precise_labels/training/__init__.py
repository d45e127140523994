"""Training-side tools: collecting `lerobot-train` / `lerobot-eval` results into the paper's table."""
