"""Layer 7, studies: what is done with many solves: bands, random excitation, variants,
periodic chains, and the paper's raft (section 6) as a ready-made model.
"""
