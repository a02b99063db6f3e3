<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<nodes>
    <node id="main_start" x="-463.65" y="0.00" type="priority"/>
    <node id="ramp_start" x="-447.85" y="-120.00" type="priority"/>
    <node id="M" x="0.00" y="0.00" type="priority"/>
    <node id="out_end" x="201.71" y="0.00" type="priority"/>
</nodes>
