"""The service around the loop: the daemon, control socket, systemd notify, real-time set-up, logs, telemetry."""
