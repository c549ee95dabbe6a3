"""The biped as an optimisation problem: objectives, the design space, the batch builder."""
