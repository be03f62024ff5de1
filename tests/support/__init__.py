"""Helpers the test modules share: small scenes the project generates itself."""
