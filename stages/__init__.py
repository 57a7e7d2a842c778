"""The science of monopose: one module per stage, pure functions of numpy arrays.

Stages never open artifact files; ``monopose_cli`` hands them arrays and writes
what they return.
"""
