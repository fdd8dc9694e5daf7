"""The studies: paper, failure, uncertainty, trade-off, replay of recordings, calibration."""
