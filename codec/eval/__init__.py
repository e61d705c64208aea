"""Measuring the codec: RMS surface distance and the remeshing error (``metrics``),
rate-distortion, BD-rate and plots (``evaluate``)."""
