"""The bottom layer: the model every other package shares (kinematics, geometry, routes, the
fault plan, the run spec). Pure: numpy and the standard library; imports nothing of ours."""
