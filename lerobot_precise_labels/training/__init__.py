"""Training-side tools: collecting `lerobot-train` / `lerobot-eval` results into the paper's table,
and the policy settings our recipes and benchmarks share."""

# LeRobot's DiffusionConfig normalises VISUAL, STATE and ACTION features only: any other type
# (ENV: observation.environment_state) gets NormalizationMode.IDENTITY from
# NormalizerProcessorStep (lerobot 0.6.1, processor/normalize_processor.py: `norm_map.get(type,
# IDENTITY)`), so the objects' positions reached the network raw, in metres: square's nut moves
# over a few centimetres around (-0.11, 0.1, 0.83) m, a 0.03-wide slice of its input where the
# tool state spans [-1, 1]. Every low-dim config here normalises ENV as STATE is
# (tests/test_training.py checks both LeRobot's default and ours).
NORMALIZATION_MAPPING = {"VISUAL": "MEAN_STD", "STATE": "MIN_MAX", "ENV": "MIN_MAX", "ACTION": "MIN_MAX"}
