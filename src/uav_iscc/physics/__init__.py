"""The models of Sec. II, one module each. Equation numbers are the compiled paper's."""
