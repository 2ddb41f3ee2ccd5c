"""Learned policies: the FiLM backbone, behaviour cloning, ONNX export and execution."""
