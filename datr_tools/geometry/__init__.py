"""Point-cloud geometry shared by the stages: the trunk axis and foot, connected components."""
