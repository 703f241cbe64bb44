"""Hand pose from a photo: MediaPipe's hand landmarker in a detector chain that works
on hands holding objects, then a fit of ddfho's hand to the 21 landmarks.

- :mod:`~ddfho.handpose.landmarker`: MediaPipe on its bundled models (optional
  dependency ``ddfho[handpose]``; a missing install gives a one-line hint);
- :mod:`~ddfho.handpose.detect`: the stages (hand box, whole image, crop search);
- :mod:`~ddfho.handpose.fit`: rigid start and robust refinement of the hand pose;
- :mod:`~ddfho.handpose.intrinsics`: K of a photo without a camera file;
- :mod:`~ddfho.handpose.photo`: photo -> pose file (``ddfho hand detect``);
- :mod:`~ddfho.handpose.overlay`: the fitted hand drawn over the photo.

Nothing here imports mediapipe until a detector is made.  Docs: docs/handpose.md.
"""
