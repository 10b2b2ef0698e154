"""Property-based fuzzing of the readers (issue 11): mutants of real files must end
with the package's own errors, in bounded time and memory."""
