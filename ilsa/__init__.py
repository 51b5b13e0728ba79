"""ILSA: Incrementally Learned Shared Autonomy (Tao et al.).

The method (task specs, kinematic trajectories, the action model, losses, arbitration,
corrected trajectories, layered supervision, partial update, ablation variants), the MuJoCo
simulation of both tasks on a 6-DOF Kinova Gen3 (`ilsa.sim`), and the operators that drive it
(`ilsa.operators`).
"""

__version__ = "0.1.0"
