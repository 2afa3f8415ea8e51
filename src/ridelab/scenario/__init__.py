"""The scenario: its schema (`schema`), the words of its keys (`keys`), its checks across keys (`checks`) and the
files it comes from and goes to (`files`: parse, load, the built-in paper scenario, TOML out).
"""
