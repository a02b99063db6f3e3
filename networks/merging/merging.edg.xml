<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<edges>
    <edge id="main" from="main_start" to="M" numLanes="1" speed="20.0" spreadType="center" priority="2"/>
    <edge id="ramp" from="ramp_start" to="M" numLanes="1" speed="20.0" spreadType="center" priority="1"/>
    <edge id="out" from="M" to="out_end" numLanes="1" speed="20.0" spreadType="center" priority="2"/>
</edges>
