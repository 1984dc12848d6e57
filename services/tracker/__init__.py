"""services/tracker."""
