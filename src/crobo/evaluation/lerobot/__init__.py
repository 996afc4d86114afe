"""crobo's suites and policies inside LeRobot, checked against crobo's own harness: the
agreement harness (`agreement`), crobo's rollout of a LeRobot-trained policy (`rollout`) and
the table they make (`report`)."""
