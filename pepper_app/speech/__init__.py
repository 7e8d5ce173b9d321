"""Offline speech-to-text: engines, end-pointing, WAV input and a domain language model.

Not robot-specific: a backend feeds 16 kHz 16-bit mono PCM into a
`StreamListener` (voice activity detection + one `Recogniser`) and gets partial
and final hypotheses back; `pepper-app listen transcribe` runs the same
recognisers on a WAV file. One module per engine, each importing its package only
when built, so a missing engine is a `ConfigError` at start-up rather than an
import failure.
"""
