<?xml version="1.0" encoding="UTF-8"?>
<!-- Through movements only. -->
<connections>
    <connection from="WtoJ1" to="J1toJ2"/>
    <connection from="J2toJ1" to="J1toW"/>
    <connection from="N1toJ1" to="J1toS1"/>
    <connection from="S1toJ1" to="J1toN1"/>
    <connection from="J1toJ2" to="J2toJ3"/>
    <connection from="J3toJ2" to="J2toJ1"/>
    <connection from="N2toJ2" to="J2toS2"/>
    <connection from="S2toJ2" to="J2toN2"/>
    <connection from="J2toJ3" to="J3toE"/>
    <connection from="EtoJ3" to="J3toJ2"/>
    <connection from="N3toJ3" to="J3toS3"/>
    <connection from="S3toJ3" to="J3toN3"/>
</connections>
