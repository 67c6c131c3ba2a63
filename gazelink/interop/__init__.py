"""Speaking the field's languages (docs/interop.md).

Outputs, driven by `gazelink bridge` from a gazelink stream: `lsl` (a Lab Streaming Layer
outlet), `pupil` (a Pupil Network API server), `vmc` (the VMC protocol over OSC) and `vrchat`
(VRChat's OSC eye tracking). Inputs, `gazelink send` sources: `pupil_source` (Pupil Core over
its Network API) and `lsl_source` (any LSL gaze stream). `mapping` holds the frames, units and
clocks they share. pylsl, python-osc and msgpack are the `interop` extra: each module imports
only the one it needs.
"""
