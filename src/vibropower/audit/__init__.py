"""Layer 5, audit: power balance, passivity, joint conditions, conditioning and the
lost-digits estimate of a solved system (:mod:`.checks` for chains,
:mod:`.assembly_checks` for assemblies).
"""
