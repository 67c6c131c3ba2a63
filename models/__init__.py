"""What gazelink draws and runs: the default avatar (`avatar`, shipped as default_avatar.glb),
bring-your-own glTF avatars (`gltf`), the room (`room`), mesh primitives (`geometry`) and the
ONNX models with their sha256 registry (`registry`)."""
