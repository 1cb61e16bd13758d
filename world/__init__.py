"""World: ground truth of the swarm (unicycle kinematics, speed limits, range-limited sensing).

Pure modules (`kinematics`, `sensing`, `placement`, `world`) import numpy and the standard
library only; `node` wraps them in a Zenoh process.
"""
