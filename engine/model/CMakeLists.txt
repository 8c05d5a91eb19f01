# treecage::model — the tree: mesh, branch hierarchy, validation. No I/O; everything builds on it.
treecage_module(NAME model
    SOURCES src/tree_model.cpp src/validate.cpp
    PUBLIC_DEPS glm::glm)
