"""Shared body-model code: skeleton and forward kinematics, quaternions, camera,
tapered cylinders and the 2D part state X."""
