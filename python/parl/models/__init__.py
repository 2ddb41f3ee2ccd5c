"""Models: the learned state abstraction, transition and feasibility, and their ONNX export."""
