"""Reports: design and run summaries for people and for --json, and plots of telemetry."""
