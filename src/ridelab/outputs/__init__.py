"""Outputs: the `metrics.json` document (`document`), numeric tables (`tables`), the run's files and terminal table
(`files`), the figures (`plots`, the only module that imports matplotlib), the HTML page (`page`) and deployable
controllers (`export`).
"""
