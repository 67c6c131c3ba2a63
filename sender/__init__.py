"""The sending half: where one participant looks and when they blink.

Sources (`capture`, `hid_tracker` with `hid_reports` and `hid_blinks`, `sources`, `synthetic`,
`replay_timing`) give frames or samples; the `estimator` turns a frame into a gaze state
(landmarks → head pose → gaze rays → lids and blinks → fixation → room hit and snapping);
`gaze_tail` is what the camera and HID estimators share from the gaze direction on; the
`encoder` turns states into wire messages; `loop` (SenderLoop) runs source → encoder → publisher."""
