"""Pure control layer: the controller plug-in interface, the registry and the controllers."""
