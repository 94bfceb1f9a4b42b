"""Operations: validate and allocate, then call the kernels."""
