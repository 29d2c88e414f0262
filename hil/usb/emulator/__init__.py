"""The emulated USB tree: `devices` (what each device answers to GET_DESCRIPTOR, built from the board file) and
`tree` (a pyusb backend presenting the root hub, the XR22417 and whatever is plugged into it)."""
