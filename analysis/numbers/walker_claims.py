"""What the study "Learning to walk with TD3-FORK+BC" reports for BipedalWalker-v3: the
claims the walker report checks, and the only typed-in numbers in it."""

STUDY_NAME = "Learning to walk with TD3-FORK+BC"
STUDY_ENV = "BipedalWalker-v3"
STUDY_SCORE = 300.0
STUDY_FIRST_EPISODES = (300, 400)  # a score of 300 first reached between these episodes
STUDY_STREAK = 100  # ... and 300+ for this many consecutive episodes
STUDY_STREAK_FROM = 645  # ... from this episode on
