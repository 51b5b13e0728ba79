"""ILSA: Incrementally Learned Shared Autonomy (Tao et al.).

The method (task specs, kinematic trajectories, the action model, losses, arbitration,
corrected trajectories, layered supervision, partial update, ablation variants), the closed-loop
trial runner (`ilsa.trial`) and the `Robot` interface it drives (`ilsa.robot`), the MuJoCo
simulation of both tasks on a 6-DOF Kinova Gen3 that implements it (`ilsa.sim`), and the
operators that drive a trial (`ilsa.operators`). The package itself holds only `__version__`;
import the modules (`from ilsa.tasks import get_task`).
"""

__version__ = "0.1.0"
