"""The sending half: where one participant looks and when they blink.

Sources (`capture`, `hid_tracker`, `sources`, `synthetic`) give frames or samples; the
`estimator` turns a frame into a gaze state (landmarks → head pose → gaze rays → lids and blinks
→ fixation → room hit and snapping); the `encoder` turns states into wire messages."""
