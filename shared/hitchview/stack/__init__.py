"""The stack on one machine: the launcher behind `hitchview up`, its supervisor and bus monitor."""
