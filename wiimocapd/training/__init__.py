"""Offline model building: the paired training set, fitting a method, the shipped recipes."""
