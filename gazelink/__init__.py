"""gazelink: telepresence with transmitted gaze.

One namespace holds the whole product (the repository's folders are mapped into it by
pyproject's package-dir):

- `gazelink.protocol` — the wire contract both halves share: messages, codec, transport
  (the only ZeroMQ code), clock, session layout, recordings.
- `gazelink.sender` — a participant's gaze and blinks: sources (camera, video, HID, replay),
  the estimator, the encoder.
- `gazelink.receiver` — the remote avatars: session, animation, scene, viewpoint, stereo,
  render (the only moderngl code), window and file outputs.
- `gazelink.models` — avatars (generated and glTF), the room, the ONNX models and their registry.
- `gazelink.commands` — the `gazelink` command line, one module per command.
- `gazelink.study` — the paper's eye-contact experiment.
"""

import importlib.metadata

#: the installed distribution's version; pyproject.toml is its one source
__version__ = importlib.metadata.version("gazelink")
