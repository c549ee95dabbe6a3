"""Tests that docs/ and the committed tables agree with the code that documents them."""
