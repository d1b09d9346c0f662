"""The tilted-plane bird's-eye-view renderer (seed sections 3.1, 3.4.4, 3.5)."""
