"""The paper's eye-contact experiment: its design, stimuli, presentation to people in a window,
the model observer, and the analysis of ratings."""
