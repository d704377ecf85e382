"""The paper's experiments: each module regenerates one part of reports/ from scratch."""
