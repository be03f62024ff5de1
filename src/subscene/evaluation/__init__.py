"""Reference cleaning, registration and CloudCompare-style cloud-to-cloud distances."""
