"""R2R-CE episodes: the file format, its loader and vocabulary, shared by envs and training."""

from tinav.data.episodes import (
    DATASET_MARKER,
    DATASET_VERSION,
    FORMAT_VERSION,
    DatasetFormatError,
    Episode,
    SceneStore,
    Vocabulary,
    check_dataset,
    check_episodes,
    heading_to_quaternion,
    load_split,
    quaternion_to_heading,
    read_split,
    save_split,
    split_path,
    tokenize,
)

__all__ = [
    "DATASET_MARKER",
    "DATASET_VERSION",
    "FORMAT_VERSION",
    "DatasetFormatError",
    "Episode",
    "SceneStore",
    "Vocabulary",
    "check_dataset",
    "check_episodes",
    "heading_to_quaternion",
    "load_split",
    "quaternion_to_heading",
    "read_split",
    "save_split",
    "split_path",
    "tokenize",
]
