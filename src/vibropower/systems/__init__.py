"""Layer 3, systems: the front ends that join parts (:class:`~.chain.Chain`,
:class:`~.assembly.Assembly`) and the result types over their DOFs.

Stands on core and models; see docs/architecture.md for the imports that still reach
upward from here (listed in pyproject.toml's import contract, each to be removed).
"""
