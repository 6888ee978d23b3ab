"""Design studies on HPA sizing: static figures per design, executors, summaries and plots."""
