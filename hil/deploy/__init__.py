"""Deployment beyond one machine: compose files from a scenario, the image's health check
and its build-time warm-up (docker/ holds the Dockerfile and the generated compose files)."""
