"""Building FMUs: packaging the slaves, completing the model descriptions, unpacking safely."""
