"""Roads: the ISO 8608 model (`spec`), profiles drawn from it (`profiles`), the wheel inputs (`inputs`), the
continuous road sampled without error (`continuous`), deterministic events (`events`), measured profiles read from
files (`measured`), a profile's ISO 8608 class and IRI (`roughness`) and the compiled recursions (`kernels`).
"""
