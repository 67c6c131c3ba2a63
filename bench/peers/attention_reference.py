"""The TFLite original of MediaPipe's attention face mesh (face_landmark_with_attention.tflite, its
custom ops included) run by MediaPipe's own interpreter on given 192×192 crops: the reference that
tools/convert_mediapipe.py checks the ONNX conversion against. Runs in bench/.venv-peers (the
mediapipe wheel), never in gazelink's own environment, so it imports nothing of gazelink.

    python attention_reference.py CROPS.npy OUT.npz

CROPS.npy: N×192×192×3 uint8 RGB crops. OUT.npz: one N×K float32 array per model output, named
as in the TFLite file (output_mesh_identity, output_lips, output_left_eye, output_right_eye,
output_left_iris, output_right_iris, conv_faceflag), raw: crop pixels, the face flag a logit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

MODEL = "mediapipe/modules/face_landmark/face_landmark_with_attention.tflite"
OUTPUTS = ("output_mesh_identity", "output_lips", "output_left_eye", "output_right_eye",
           "output_left_iris", "output_right_iris", "conv_faceflag")

# The crop goes in as it is (a 192×192 image onto a 192×192 tensor: an identity warp), scaled to
# [0, 1] as gazelink feeds the converted model; the custom op resolver brings MediaPipe's three ops.
GRAPH = """
input_stream: "image"
node {{
  calculator: "ImageToTensorCalculator"
  input_stream: "IMAGE:image"
  output_stream: "TENSORS:input_tensors"
  options {{ [mediapipe.ImageToTensorCalculatorOptions.ext] {{
    output_tensor_width: 192 output_tensor_height: 192
    output_tensor_float_range {{ min: 0.0 max: 1.0 }} }} }}
}}
node {{
  calculator: "TfLiteCustomOpResolverCalculator"
  output_side_packet: "OP_RESOLVER:op_resolver"
}}
node {{
  calculator: "InferenceCalculator"
  input_stream: "TENSORS:input_tensors"
  input_side_packet: "OP_RESOLVER:op_resolver"
  output_stream: "TENSORS:output_tensors"
  options {{ [mediapipe.InferenceCalculatorOptions.ext] {{
    model_path: "{model}" delegate {{ tflite {{}} }} }} }}
}}
node {{
  calculator: "SplitTensorVectorCalculator"
  input_stream: "output_tensors"
  {split_outputs}
  options {{ [mediapipe.SplitVectorCalculatorOptions.ext] {{ {ranges} }} }}
}}
{floats}
"""


def graph_text() -> str:
    split = "\n  ".join(f'output_stream: "t{i}"' for i in range(len(OUTPUTS)))
    ranges = " ".join(f"ranges {{ begin: {i} end: {i + 1} }}" for i in range(len(OUTPUTS)))
    floats = "\n".join(f'node {{ calculator: "TensorsToFloatsCalculator" input_stream: "TENSORS:t{i}" '
                       f'output_stream: "FLOATS:f{i}" }}' for i in range(len(OUTPUTS)))
    return GRAPH.format(model=MODEL, split_outputs=split, ranges=ranges, floats=floats)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("crops")
    ap.add_argument("out")
    args = ap.parse_args()
    import mediapipe as mp
    from google.protobuf import text_format
    from mediapipe.framework import calculator_pb2
    from mediapipe.python._framework_bindings import resource_util

    resource_util.set_resource_dir(str(Path(mp.__file__).resolve().parents[1]))
    config = text_format.Parse(graph_text(), calculator_pb2.CalculatorGraphConfig())
    graph = mp.CalculatorGraph(graph_config=config)
    got: dict[int, list[np.ndarray]] = {i: [] for i in range(len(OUTPUTS))}
    for i in range(len(OUTPUTS)):
        graph.observe_output_stream(
            f"f{i}", lambda _s, p, i=i: got[i].append(np.array(mp.packet_getter.get_float_list(p), np.float32)))
    graph.start_run()
    crops = np.load(args.crops)
    for t, crop in enumerate(crops):
        frame = mp.ImageFrame(image_format=mp.ImageFormat.SRGB, data=np.ascontiguousarray(crop))
        graph.add_packet_to_input_stream("image", mp.packet_creator.create_image_frame(frame).at(t))
    graph.close()
    np.savez(args.out, **{name: np.stack(got[i]) for i, name in enumerate(OUTPUTS)})


if __name__ == "__main__":
    main()
