"""The conductor and what it produces: one mission's loop over the data path, the offline
initialisation of the decision function, results, figures and the video."""
