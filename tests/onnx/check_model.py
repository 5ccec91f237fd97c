"""Checks an exported model with onnx.checker and runs it in Python's onnxruntime.

usage: check_model.py MODEL INPUT.npy EXPECTED.npy — exits non-zero when the checker
refuses the model or an output differs from EXPECTED by more than 1e-4.
"""
import sys

import numpy as np
import onnx
import onnxruntime as ort

model_path, input_path, expected_path = sys.argv[1:4]
onnx.checker.check_model(onnx.load(model_path), full_check=True)
session = ort.InferenceSession(model_path, providers=["CPUExecutionProvider"])
name = session.get_inputs()[0].name
got = session.run(None, {name: np.load(input_path)})[0]
expected = np.load(expected_path)
worst = float(np.max(np.abs(got - expected)))
print(f"onnx.checker passed; onnxruntime {ort.__version__}: largest difference {worst:.3g}")
sys.exit(0 if got.shape == expected.shape and worst <= 1e-4 else 1)
