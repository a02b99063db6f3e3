<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<connections>
    <connection from="main" to="out" fromLane="0" toLane="0"/>
    <connection from="ramp" to="out" fromLane="0" toLane="0"/>
</connections>
